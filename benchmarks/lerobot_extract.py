"""Extract from a LeRobot dataset vs from the same demos as mp4 files (issue 16, "done when").

Re-encodes the bundled cow_top demos (demos/cow_top/*.mp4) into a LeRobot v3.0 dataset with
AV1 video (LeRobot's defaults: libsvtav1, crf 30, g 2), writes a task file that names the
dataset instead of the mp4s, runs ``extract`` on both with the same detectors and prints
per object: relevant on both?, goal mean difference (px), and per-demo last-location
differences. Nothing trains when the cache holds the default cow_top detectors::

    OMP_NUM_THREADS=1 python -m benchmarks.lerobot_extract --cache-dir /work/cache-final

(``--vcodec libx264`` for h264, ``--version v2.1`` for the older layout.)
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

from benchmarks import lerobot_fixtures as lf
from lfd_nemo.config import TaskConfig
from lfd_nemo.pipeline import ExtractError, extract

ROOT = Path(__file__).resolve().parents[1]
CAMERA = "observation.images.top"


def lerobot_task(task_yaml: Path, dataset: Path, out_yaml: Path) -> Path:
    """A copy of `task_yaml` whose demonstrations are the episodes of `dataset`."""
    data = yaml.safe_load(task_yaml.read_text())
    base = task_yaml.resolve().parent
    data["objects"] = {k: str((base / v).resolve()) for k, v in data["objects"].items()}
    data["negatives"] = [str((base / v).resolve()) for v in data.get("negatives", [])]
    data["demonstrations"] = [{"lerobot": str(dataset), "camera": CAMERA}]
    out_yaml.write_text(yaml.safe_dump(data, sort_keys=False))
    return out_yaml


def compare(a, b) -> tuple[bool, float, float]:
    """(same relevant set, max goal-mean difference px, max per-demo last-xy difference px)."""
    same = a.relevant_objects == b.relevant_objects
    goal_d, demo_d = 0.0, 0.0
    for name, oa in a.objects.items():
        ob = b.objects[name]
        if oa.goal is not None and ob.goal is not None:
            goal_d = max(goal_d, float(np.hypot(*np.subtract(oa.goal.mean, ob.goal.mean))))
        for da, db in zip(oa.demos, ob.demos, strict=True):
            if da.last.xy is not None and db.last.xy is not None:
                demo_d = max(demo_d, float(np.hypot(*np.subtract(da.last.xy, db.last.xy))))
    return same, goal_d, demo_d


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", type=Path, default=ROOT / "tasks" / "cow_top.yaml")
    ap.add_argument("--cache-dir", type=Path, default=None)
    ap.add_argument("--vcodec", default="libsvtav1")
    ap.add_argument("--version", choices=("v3.0", "v2.1"), default="v3.0")
    ap.add_argument("--work", type=Path, default=None, help="keep the dataset and outputs here")
    args = ap.parse_args()
    work = args.work or Path(tempfile.mkdtemp(prefix="lerobot-extract-"))
    task = TaskConfig.load(args.task)
    dataset = work / f"dataset_{args.version}_{args.vcodec}"
    shutil.rmtree(dataset, ignore_errors=True)
    write = lf.write_v30 if args.version == "v3.0" else lf.write_v21
    t0 = time.perf_counter()
    write(dataset, [lf.mp4_frames(p) for p in task.demonstrations], CAMERA, vcodec=args.vcodec)
    print(
        f"dataset {args.version} {args.vcodec}: {len(task.demonstrations)} episodes in "
        f"{time.perf_counter() - t0:.1f} s -> {dataset}"
    )
    lr_task = TaskConfig.load(lerobot_task(args.task, dataset, work / "task_lerobot.yaml"))

    runs = {}
    for name, t in (("mp4", task), ("lerobot", lr_task)):
        t0 = time.perf_counter()
        try:
            res = extract(t, work / f"out_{name}", cache_dir=args.cache_dir, recording=False)
        except ExtractError as err:  # written; an object unseen somewhere is compared as it is
            print(f"note: {name}: {err}")
            res = err.result
        runs[name] = res.goal
        print(
            f"extract on {name}: {time.perf_counter() - t0:.1f} s, trained {res.trained or 'none'}"
        )
    same, goal_d, demo_d = compare(runs["mp4"], runs["lerobot"])
    print(
        f"relevant: mp4 {runs['mp4'].relevant_objects}, lerobot {runs['lerobot'].relevant_objects}"
    )
    print(f"same relevant set: {same}")
    print("object  goal mean mp4 -> lerobot (px)        |diff| px")
    for name, oa in runs["mp4"].objects.items():
        ob = runs["lerobot"].objects[name]
        if oa.goal is None or ob.goal is None:
            print(f"{name:7s} no goal on one side")
            continue
        d = float(np.hypot(*np.subtract(oa.goal.mean, ob.goal.mean)))
        print(
            f"{name:7s} ({oa.goal.mean[0]:6.1f}, {oa.goal.mean[1]:6.1f}) -> "
            f"({ob.goal.mean[0]:6.1f}, {ob.goal.mean[1]:6.1f})   {d:.2f}"
        )
    print(
        f"max goal-mean difference: {goal_d:.2f} px; max per-demo last-location difference: "
        f"{demo_d:.2f} px"
    )


if __name__ == "__main__":
    main()
