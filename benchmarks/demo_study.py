"""How a draw of detectors does on the bundled demonstrations: the measurement behind
`clutter`, `tta`, `distill_steps`, `hard_negatives` and `rotate`, and issue 13's check of the
bundled tasks.

`benchmarks.seed_study` scores each detector on the tabletop test video. This study takes the
five tabletop detectors of one (variant, seed) draw, as trained by the seed study (same
cache, one thread; what is missing is trained) or by ``lfd-nemo extract`` (``--threads 2``
with the extract's cache; the cache key has no thread count, so give each thread count
its own ``--cache-dir``), and runs the product's own goal and reward code over both demo
tasks (each with its task file's ``relevance_px``):

- ``wrong``: end detections more than `WRONG_PX` from the ground truth, over the first and
  last frames of all demos of ``cow_top`` and ``all_top_left``, times five objects;
- ``cow_goal_px``: distance of the ``cow_top`` goal mean to the true goal (issue 4: < 8 px);
- ``cow_top`` / ``all_top_left``: last frames where ``success`` is true (of 8 each);
- ``tasks`` (since issue 13; absent in older records): per task, `score_task`'s
  ``{"relevant", "true_relevant", "exact", "goal_px", "goal_px_max", "success_last",
  "success_first", "demos"}``. The true relevant objects are those the demo world's ground
  truth moves (mean distance of the true first and last locations >= ``relevance_px``, the
  rule the goal spec applies to detections); a goal's truth is the mean over demos of the
  true last location.

Records are JSON lines in ``<out>/demos.jsonl``, one per draw. ``python -m benchmarks.run_all
--seeds ...`` records the default config's draws (``<out>/seeds/demos.jsonl``); for other
variants::

    python -m benchmarks.demo_study --seeds 0 1 2 --variant hard_negatives=3,rotate=true \\
        --out benchmarks/results/seeds
    python -m benchmarks.demo_study --out benchmarks/results/seeds --analyse-only
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.seed_study import load_records, parse_variant, variant_name

logger = logging.getLogger(__name__)

ROOT = Path(__file__).resolve().parents[1]
TASKS = ("cow_top", "all_top_left")
WRONG_PX = 15.0


def _truth(video: Path) -> dict[str, np.ndarray]:
    """Object -> ``(2, 2)`` true (first, last) location of one demo, px."""
    gt = json.loads(video.with_suffix(".json").read_text())
    return {k: np.array([o["xy"][0], o["xy"][-1]], dtype=float) for k, o in gt["objects"].items()}


def true_relevant(truths: Sequence[dict[str, np.ndarray]], relevance_px: float) -> list[str]:
    """Objects the ground truth moves: mean true first->last distance >= ``relevance_px``.

    The same rule as `lfd_nemo.goals.object_goal`, applied to the true locations.

    Args:
        truths: per demo, `_truth`'s object -> ``(2, 2)`` true (first, last) location, px.
        relevance_px: the task's motion threshold, px.
    """
    motion = {
        k: float(np.mean([np.hypot(*(t[k][1] - t[k][0])) for t in truths])) for k in truths[0]
    }
    return [k for k, m in motion.items() if m >= relevance_px]


def score_task(goal: Any, truths: Sequence[dict[str, np.ndarray]], successes: Sequence) -> dict:
    """What issue 13 checks on one task, from its goal spec and the ground truth.

    Args:
        goal: the task's `lfd_nemo.spec.GoalSpec`.
        truths: per demo, object -> ``(2, 2)`` true (first, last) location, px.
        successes: per demo, ``(first, last)`` bool: ``success`` at its first and last frame.

    Returns:
        ``{"relevant", "true_relevant"}`` (object lists, task order), ``"exact"`` (the two
        agree), ``"goal_px"`` (truly relevant object -> distance of its goal mean to the
        mean of the true last locations, px; None where the spec has no goal),
        ``"goal_px_max"`` (the largest, None when one is missing), ``"success_last"``,
        ``"success_first"`` (demos with ``success`` at that end) and ``"demos"``.
    """
    truth = true_relevant(truths, goal.relevance_px)
    found = goal.relevant_objects
    goal_px: dict[str, float | None] = {}
    for k in truth:
        g = goal.objects[k].goal
        true_goal = np.mean([t[k][1] for t in truths], axis=0)
        goal_px[k] = (
            None if g is None else round(float(np.hypot(*np.subtract(g.mean, true_goal))), 2)
        )
    values = list(goal_px.values())
    return {
        "relevant": found,
        "true_relevant": truth,
        "exact": set(found) == set(truth),
        "goal_px": goal_px,
        "goal_px_max": None if None in values else max(values, default=0.0),
        "success_last": int(sum(bool(last) for _, last in successes)),
        "success_first": int(sum(bool(first) for first, _ in successes)),
        "demos": len(successes),
    }


def task_reward(task: str, detectors: dict) -> tuple[list[Path], list, Any, Any]:
    """A bundled task's demos through the product's goal and reward code.

    Returns:
        ``(paths, demos, goal, reward)``: the demo videos, their `read_demo_ends`, the
        `goal_spec` and the `RewardFunction` over ``detectors`` (object -> `Detector`).
    """
    from lfd_nemo.config import TaskConfig
    from lfd_nemo.demos import read_demo_ends
    from lfd_nemo.goals import goal_spec
    from lfd_nemo.reward import RewardFunction, build_reward_spec

    relevance_px = TaskConfig.load(ROOT / "tasks" / f"{task}.yaml").relevance_px
    paths = sorted((ROOT / "demos" / task).glob("*.mp4"))
    demos, size = read_demo_ends(paths)
    detect = {k: d.detect for k, d in detectors.items()}
    goal = goal_spec(task, size, relevance_px, demos, detect)
    rf = RewardFunction(build_reward_spec(goal, {k: k for k in detectors}), detectors)
    return paths, demos, goal, rf


def record_draw(seed: int, overrides: dict, cache: Path, threads: int) -> dict:
    """Train or load the draw's five detectors, then score them on both demo tasks.

    Returns:
        The record (module docstring): ``wrong``, ``cow_goal_px``, one success count per
        task, and ``tasks``: task -> `score_task`.
    """
    detectors = draw_detectors(seed, overrides, cache, threads)
    row: dict = {"variant": variant_name(overrides), "seed": seed, "threads": threads}
    return {**row, **score_draw(detectors)}


def draw_detectors(seed: int, overrides: dict, cache: Path, threads: int) -> dict:
    """The draw's five tabletop detectors (object -> `Detector`), trained or loaded from
    ``cache`` (`benchmarks.accuracy.train_cached`) on `threads` torch threads."""
    import torch

    from benchmarks.accuracy import demo_settings, train_cached
    from lfd_nemo.config import TaskConfig
    from lfd_nemo.train import TrainConfig

    torch.set_num_threads(threads)
    setting = demo_settings(ROOT)["tabletop"]
    objects = list(TaskConfig.load(ROOT / "tasks" / "all_top_left.yaml").objects)
    # from_dict, as for a task file: "clutter=0" gives the float the default has, so the
    # detector has the same cache key as `lfd-nemo extract` with the same config
    cfg = TrainConfig.from_dict({"seed": seed, **overrides})
    detectors = {}
    for obj in objects:
        positive, negatives = setting.training_videos(obj, objects)
        detectors[obj], _ = train_cached(positive, negatives, cfg, cache, obj)
    return detectors


def score_draw(detectors: dict) -> dict:
    """`record_draw`'s scores of `detectors` (object -> `Detector`) on both demo tasks."""
    row: dict = {}
    wrong = 0
    tasks = {}
    for task in TASKS:
        paths, demos, goal, rf = task_reward(task, detectors)
        truths = [_truth(p) for p in paths]
        successes = []
        for demo, truth in zip(demos, truths, strict=True):
            frames = np.concatenate([demo.first_frames[:1], demo.last_frames[:1]])
            successes.append(tuple(bool(v) for v in rf.evaluate(frames).success))
            for k, d in detectors.items():
                err = np.linalg.norm(d.detect(frames).xy - truth[k], axis=1)
                wrong += int((err > WRONG_PX).sum())
        row[task] = sum(last for _, last in successes)
        tasks[task] = score_task(goal, truths, successes)
        if task == "cow_top":
            g = goal.objects["cow"].goal
            true_goal = np.mean([t["cow"][1] for t in truths], axis=0)
            row["cow_goal_px"] = (
                None if g is None else round(float(np.hypot(*np.subtract(g.mean, true_goal))), 2)
            )
    row["wrong"] = wrong
    row["tasks"] = tasks
    return row


def markdown(records: Sequence[dict]) -> str:
    """One row per draw; the issue-13 columns where the records have them (``tasks``)."""
    new = any("tasks" in r for r in records)
    head = (
        "| variant | seed | threads | wrong end detections | cow_top goal px "
        "| cow_top success | all_top_left success |"
    )
    if new:
        head += " relevant sets exact | largest relevant goal px | success on a first frame |"
    lines = [head, "|---|---|---|---|---|---|---|" + ("---|---|---|" if new else "")]
    for r in records:
        line = (
            f"| {r['variant']} | {r['seed']} | {r['threads']} | {r['wrong']} | "
            f"{r['cow_goal_px']} | {r['cow_top']}/8 | {r['all_top_left']}/8 |"
        )
        if new:
            t = r.get("tasks")
            if t is None:
                line += " | | |"
            else:
                exact = "yes" if all(v["exact"] for v in t.values()) else "no"
                gaps = [v["goal_px_max"] for v in t.values()]
                gap = "missing" if None in gaps else f"{max(gaps):.1f}"
                first = sum(v["success_first"] for v in t.values())
                line += f" {exact} | {gap} | {first} |"
        lines.append(line)
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.demo_study",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--seeds", type=int, nargs="*", default=[0, 1, 2])
    parser.add_argument("--variant", action="append", default=[], help="e.g. rotate=true")
    parser.add_argument("--threads", type=int, default=1, help="torch threads for training")
    parser.add_argument("--out", type=Path, default=ROOT / "out" / "seed_study")
    parser.add_argument("--cache-dir", type=Path, help="detector cache (default <out>/cache)")
    parser.add_argument("--analyse-only", action="store_true")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s", datefmt="%H:%M:%S")
    path = args.out / "demos.jsonl"
    if not args.analyse_only:
        done = {(r["variant"], r["seed"], r["threads"]) for r in load_records(path)}
        path.parent.mkdir(parents=True, exist_ok=True)
        for overrides in [parse_variant(v) for v in args.variant] or [{}]:
            for seed in args.seeds:
                if (variant_name(overrides), seed, args.threads) in done:
                    continue
                row = record_draw(
                    seed, overrides, args.cache_dir or args.out / "cache", args.threads
                )
                logger.info("%s", row)
                with path.open("a") as f:
                    f.write(json.dumps(row) + "\n")
    records = load_records(path)
    if not records:
        sys.stderr.write(f"demo_study: no records in {path}\n")
        return 2
    print(markdown(records))
    return 0


if __name__ == "__main__":
    sys.exit(main())
