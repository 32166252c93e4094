"""How often the goal-frame rule invents a relation (issue 15), from detections, not labels.

    .venv/bin/python -m benchmarks.relation_controls --cache-dir ~/.cache/lfd-nemo
    .venv/bin/python -m benchmarks.relation_controls --goals out/*/goal.json

Input: the goal.json of the three bundled tasks (``cow_top``, ``all_top_left``,
``cow_right_of_cube``), extracted here with the given detector cache unless ``--goals`` names
existing files. Only the detectors' per-demo last locations in those files are used.

Per task and relevant object, for K = 4, 5, 6 and all demos:

- **as demonstrated**: K demos drawn at random (every subset when there are at most
  `DRAWS` of them); the fraction where the object's goal becomes relative, and to what.
- **shuffled control**: the same draws (`DRAWS` trials at least: several derangements of
  one subset when there are fewer subsets), but the object's own demos are deranged (demo i's
  last location paired with the other objects' locations of demo p(i), p without a fixed
  point), which destroys every relation it has and keeps its image-frame spread. A relative
  frame chosen there is a false relation; its rate is the figure of docs/specs.md.

Prints a table and, with ``--json``, writes the figures. Asserts nothing.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from lfd_nemo.frames import choose_frames
from lfd_nemo.reward import default_min_std
from lfd_nemo.spec import GoalSpec, ObjectGoal

TASKS = ("cow_top", "all_top_left", "cow_right_of_cube")
SIZES = (4, 5, 6, None)  # None: all demos
DRAWS = 300  # random draws per (object, K)
SEED = 0


def _extract(task: str, out: Path, cache: Path) -> Path:
    from lfd_nemo.config import TaskConfig
    from lfd_nemo.pipeline import ExtractError, extract

    config = TaskConfig.load(Path("tasks") / f"{task}.yaml")
    try:
        result = extract(config, out / task, cache_dir=cache)
    except ExtractError as err:  # written; an object unseen somewhere is read as it is
        print(f"note: {task}: {err}")
        result = err.result
    if result.trained:
        print(f"note: {task} trained {', '.join(result.trained)} (not in the cache)")
    return Path(result.paths["goal"])


def _subset(objects: dict[str, ObjectGoal], idx: Sequence[int]) -> dict[str, ObjectGoal]:
    return {n: dataclasses.replace(o, demos=[o.demos[i] for i in idx]) for n, o in objects.items()}


def _derange(rng: np.random.Generator, k: int) -> list[int]:
    while True:
        p = rng.permutation(k)
        if (p != np.arange(k)).all():
            return [int(i) for i in p]


def _draws(rng: np.random.Generator, n: int, k: int) -> list[list[int]]:
    subsets = list(itertools.combinations(range(n), k))
    if len(subsets) <= DRAWS:
        return [list(s) for s in subsets]
    return [sorted(rng.choice(n, size=k, replace=False).tolist()) for _ in range(DRAWS)]


def controls(goal: GoalSpec, rng: np.random.Generator) -> list[dict]:
    """One row per relevant object and K: relation rates as demonstrated and shuffled."""
    floor = default_min_std(goal.frame_size)
    n = len(next(iter(goal.objects.values())).demos)
    rows = []
    for name in goal.relevant_objects:
        for size in SIZES:
            k = n if size is None else size
            if k > n:
                continue
            draws = _draws(rng, n, k)
            kept: dict[str, int] = {}
            for idx in draws:
                ref = choose_frames(_subset(goal.objects, idx), floor)[name].relative_to
                kept[str(ref)] = kept.get(str(ref), 0) + 1
            false = 0
            trials = max(DRAWS, len(draws))  # several derangements per subset when few
            for t in range(trials):
                objects = _subset(goal.objects, draws[t % len(draws)])
                o = objects[name]
                shuffled = dict(objects)
                shuffled[name] = dataclasses.replace(
                    o, demos=[o.demos[i] for i in _derange(rng, k)]
                )
                false += choose_frames(shuffled, floor)[name].relative_to is not None
            rows.append(
                {
                    "task": goal.task,
                    "object": name,
                    "demos": k,
                    "draws": len(draws),
                    "frames_chosen": kept,
                    "shuffled_trials": trials,
                    "shuffled_false_relations": false,
                    "shuffled_false_rate": false / trials,
                }
            )
    return rows


def synthetic(rng: np.random.Generator, trials: int = 1000) -> list[dict]:
    """Label-free worst case: a moved object ending anywhere and two still objects, all at
    independent uniform places in a 320x240 frame (tests/test_frames.py's setting)."""
    from lfd_nemo.goals import object_goal
    from lfd_nemo.spec import EndDetection

    def end(p) -> EndDetection:
        return EndDetection(xy=(float(p[0]), float(p[1])), confidence=1.0, frame=0)

    rows = []
    for k in range(4, 9):
        false = 0
        for _ in range(trials):
            pts = {n: rng.uniform([40, 40], [280, 200], size=(k, 2)) for n in ("obj", "a", "b")}
            start = {"obj": rng.uniform(0, 300, (k, 2)), "a": pts["a"], "b": pts["b"]}
            objects = {
                n: object_goal(
                    [(f"d{i}", end(start[n][i]), end(pts[n][i])) for i in range(k)], 10.0, 8.0
                )
                for n in pts
            }
            false += choose_frames(objects, 8.0)["obj"].relative_to is not None
        rows.append({"demos": k, "trials": trials, "false_rate": false / trials})
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--goals", type=Path, nargs="*", help="goal.json files (default: extract)")
    parser.add_argument("--cache-dir", type=Path, help="detector cache for the extracts")
    parser.add_argument("--json", type=Path, help="also write the rows to this JSON file")
    args = parser.parse_args(argv)
    rng = np.random.default_rng(SEED)
    with tempfile.TemporaryDirectory(prefix="lfd-nemo-relations-") as tmp:
        paths = args.goals or [_extract(t, Path(tmp), args.cache_dir) for t in TASKS]
        rows = [r for p in paths for r in controls(GoalSpec.load(p), rng)]
    print(
        f"{'task':18} {'object':7} {'K':>2} {'draws':>5}  {'frame chosen (as demonstrated)':34} "
        f"{'shuffled: trials, false relations':>34}"
    )
    for r in rows:
        chosen = ", ".join(
            f"{'image' if k == 'None' else k} {v / r['draws']:.0%}"
            for k, v in sorted(r["frames_chosen"].items(), key=lambda kv: -kv[1])
        )
        print(
            f"{r['task']:18} {r['object']:7} {r['demos']:2d} {r['draws']:5d}  {chosen:34} "
            f"{r['shuffled_trials']:6d} {r['shuffled_false_relations']:5d} "
            f"({r['shuffled_false_rate']:6.1%})"
        )
    total = sum(r["shuffled_false_relations"] for r in rows)
    draws = sum(r["shuffled_trials"] for r in rows)
    print(f"shuffled controls, all rows: {total} false relations in {draws} ({total / draws:.2%})")
    synth = synthetic(rng)
    print(
        "synthetic independent layouts, false relations: "
        + ", ".join(f"K={r['demos']} {r['false_rate']:.1%}" for r in synth)
    )
    rows.append({"synthetic_independent": synth})
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(rows, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
