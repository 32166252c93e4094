"""Does training in bf16 give detectors as dependable as fp32? The cow of the demo world.

On a CPU with bf16 (`lfd_nemo.model.resolve_precision`), ``precision: auto`` trains with
bf16 autocast; every accuracy figure in docs/benchmarks.md was measured on fp32 draws. This
study trains the default cow detector (`TrainConfig()` with the task's overrides, the
other objects' videos and the hand as negatives) in both precisions and seeds 0-2, and
scores it on the 8 ``cow_top`` demonstrations against their ground truth: per demo the
median distance to the cow's centre (px) and the frames where it is off by more than 20 px
(the cow is about 20 px wide). Nothing learned from the labels reaches training.

    python -m benchmarks.studies.bf16_training --out benchmarks/studies/bf16_training/records.jsonl

Record: ``benchmarks/studies/bf16_training/records.jsonl`` (docs/benchmarks.md, under the
first table). Training precision only; detection runs in the precision the detector keeps.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import platform
import time
from pathlib import Path

import numpy as np

from lfd_nemo.config import TaskConfig
from lfd_nemo.train import train_detector
from lfd_nemo.video import read_video

OFF_PX = 20.0  # a frame counts as lost when the centre is farther than this from the truth


def score(task: TaskConfig, precision: str, seed: int) -> dict:
    """Train the cow at `precision` and `seed`; its errors on every demonstration."""
    task = dataclasses.replace(
        task, detector={**task.detector, "precision": precision, "seed": seed}
    )
    t0 = time.perf_counter()
    det = train_detector(task.objects["cow"], task.negatives_for("cow"), task.train_config())
    seconds = time.perf_counter() - t0
    demos = []
    for video in task.demonstrations:
        gt = json.loads(video.with_suffix(".json").read_text())["objects"]["cow"]
        xy, visible = np.array(gt["xy"]), np.array(gt["visible"], dtype=bool)
        err = np.hypot(*(det.detect(read_video(video).frames).xy - xy).T)[visible]
        demos.append(
            {
                "demo": video.stem,
                "median_px": round(float(np.median(err)), 2),
                "off": int((err > OFF_PX).sum()),
                "frames": int(visible.sum()),
            }
        )
    return {
        "precision": precision,
        "seed": seed,
        "train_s": round(seconds, 1),
        "off": sum(d["off"] for d in demos),
        "frames": sum(d["frames"] for d in demos),
        "demos": demos,
        "cpu": platform.processor() or platform.machine(),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", type=Path, default=Path("tasks/cow_top.yaml"))
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--out", type=Path, help="append one JSON line per run here")
    args = parser.parse_args()
    task = TaskConfig.load(args.task)
    for seed in args.seeds:
        for precision in ("fp32", "bf16"):
            row = score(task, precision, seed)
            print(
                f"{precision} seed {seed}: {row['off']} of {row['frames']} frames off by more "
                f"than {OFF_PX:.0f} px, trained in {row['train_s']} s",
                flush=True,
            )
            if args.out:
                args.out.parent.mkdir(parents=True, exist_ok=True)
                with args.out.open("a") as fh:
                    fh.write(json.dumps(row) + "\n")


if __name__ == "__main__":
    main()
