"""Does clutter in training or in calibration fix the cable's misses in `all_top_left`? No.

Every miss of the seed records (``benchmarks/results/seeds-2026-12-18-crop``: 38 of 40 last
frames) is the cable found within 1.3 px but under its presence threshold, in the heap of
all five objects at the end of a demo: the heap's cable scores in the low tail of its
positive video, where the negatives' look-alikes (the phone's black screen) also reach.
Label-free ways to meet that, on seeds 0-4:

- ``train``: the default's cable (cached) and the cable trained with ``clutter: 0.5``
  (`lfd_nemo.batches`: half the samples get another object's still parts pasted next to
  the moving cable, the heap's situation), every other detector the seed records'; each
  scored on the tabletop test video (`benchmarks.seed_study.record_one`) and on both
  bundled tasks through the product's goal and reward code (as
  `benchmarks.demo_study.record_draw`), with each miss's cable confidence and threshold;
- ``calibrate``: the presence threshold of a cached cable (default or ``train``'s) set on
  its positive frames with one or three such pastes each (``clutter1``, ``clutter3``:
  median, 5th percentile, threshold, balanced accuracy) against the same negatives as
  `lfd_nemo.train._calibrate_presence`, next to each demo's last-frame confidence
  (``heap``); at each threshold (``own`` and the pasted ones) the share of negatives called
  present and the tabletop test video's presence decisions against the cable's visibility;
  then both tasks scored with the cable's threshold from three pastes (``tasks_clutter3``;
  the other detectors keep theirs);
- ``presence``: every cached detector of a config on the tabletop and bin: its presence
  decisions on its setting's test video against the object's visibility. Run for the
  default and for ``clutter: 0.5`` in every tabletop detector, whose seed records
  (``python -m benchmarks.seeds --variant clutter=0.5 --settings tabletop demos``) are
  kept in ``benchmarks/studies/cable_clutter/seeds_every_detector/``.

One-off (not in ``run_all``); one thread, so a rerun trains the same cable. Records in
``benchmarks/studies/cable_clutter/`` (docs/method.md, "What is left")::

    python -m benchmarks.studies.cable_clutter train --seeds 0 1 2 3 4 --cache-dir CACHE \\
        --out benchmarks/studies/cable_clutter/train.jsonl
    python -m benchmarks.studies.cable_clutter calibrate --seeds 0 1 2 3 4 --cache-dir CACHE \\
        [--variant clutter=0.5] --out benchmarks/studies/cable_clutter/calibrate.jsonl
    python -m benchmarks.studies.cable_clutter presence --seeds 0 1 2 3 4 --cache-dir CACHE \\
        [--variant clutter=0.5 --settings tabletop] \\
        --out benchmarks/studies/cable_clutter/presence.jsonl

``CACHE`` holds the seed records' detectors (``python -m benchmarks.seeds`` made them);
``train`` adds the clutter-trained cables to it (about 12 min each on one thread).
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from benchmarks.seed_study import parse_variant, record_one

ROOT = Path(__file__).resolve().parents[2]
OBJECT = "cable"
CLUTTER = {"clutter": 0.5}


def _tabletop() -> tuple:
    from benchmarks.accuracy import demo_settings
    from lfd_nemo.config import TaskConfig

    setting = demo_settings(ROOT)["tabletop"]
    objects = list(TaskConfig.load(ROOT / "tasks" / "all_top_left.yaml").objects)
    return setting, objects


def score_draw(seed: int, cable: dict, cache: Path, threshold: float | None = None) -> dict:
    """Both bundled tasks with the cable trained under ``cable`` overrides and every other
    detector the default's from ``cache`` (none is trained here); each missed last frame with
    the cable's confidence, threshold and distance to the truth. ``threshold``: the cable's
    presence threshold instead of its own."""
    from benchmarks.accuracy import train_cached
    from benchmarks.demo_study import TASKS, _truth, task_reward
    from lfd_nemo.train import TrainConfig

    setting, objects = _tabletop()
    detectors = {}
    for obj in objects:
        cfg = TrainConfig.from_dict({"seed": seed, **(cable if obj == OBJECT else {})})
        positive, negatives = setting.training_videos(obj, objects)
        detectors[obj], cached = train_cached(positive, negatives, cfg, cache, obj)
        if not cached:
            raise SystemExit(f"{obj} (seed {seed}) was not in the cache: run benchmarks.seeds")
    if threshold is not None:
        detectors[OBJECT].threshold = threshold
    row: dict = {"seed": seed, "cable": cable}
    for task in TASKS:
        paths, demos, _, rf = task_reward(task, detectors)
        first = last = 0
        misses = []
        for path, demo in zip(paths, demos, strict=True):
            frames = np.concatenate([demo.first_frames[:1], demo.last_frames[:1]])
            success = rf.evaluate(frames).success
            first, last = first + bool(success[0]), last + bool(success[1])
            if not success[1]:
                found = detectors[OBJECT].detect(frames[1:])
                truth = _truth(path)[OBJECT][1]
                misses.append(
                    {
                        "demo": path.stem,
                        "cable_confidence": round(float(found.confidence[0]), 2),
                        "cable_threshold": round(float(detectors[OBJECT].threshold), 2),
                        "cable_px": round(float(np.hypot(*(found.xy[0] - truth))), 2),
                    }
                )
        row[task] = {"last": last, "first": first, "demos": len(paths), "misses": misses}
    return row


def pasted(frames: np.ndarray, masks: np.ndarray, parts: list, sources: list, k: int, seed: int):
    """``frames`` with ``k`` random pastes each of the negatives' small still parts, behind the
    frame's own foreground (as `lfd_nemo.batches.TrainingData` pastes clutter)."""
    rng = np.random.default_rng(seed)
    pool = [(v, t) for v, p in enumerate(parts) for t in np.flatnonzero(p.any(axis=(1, 2)))]
    out = frames.copy()
    for i in range(len(out)):
        for _ in range(k):
            v, t = pool[rng.integers(len(pool))]
            where = parts[v][t] & ~masks[i]
            out[i][where] = sources[v][t][where]
    return out


def presence(
    threshold: float, test: np.ndarray, visible: np.ndarray, negatives: np.ndarray | None = None
) -> dict:
    """At ``threshold``: the test video's frames with the object called present and those
    without it called absent; with ``negatives``, the share of those called present."""
    out = {
        "test_present_given_visible": round(float(np.mean(test[visible] >= threshold)), 4),
        "test_absent_given_invisible": round(float(np.mean(test[~visible] < threshold)), 4),
    }
    if negatives is not None:
        out["negatives_present"] = round(float(np.mean(negatives >= threshold)), 4)
    return out


def calibrate(seeds: Sequence[int], variant: dict, cache: Path) -> list[dict]:
    """Thresholds of cached cables calibrated with pasted positives (module docstring)."""
    from benchmarks.accuracy import train_cached
    from benchmarks.baselines import load_ground_truth
    from lfd_nemo.batches import foreground_masks, small_parts
    from lfd_nemo.demos import read_demo_ends
    from lfd_nemo.motion import evenly
    from lfd_nemo.train import TrainConfig, calibrate_threshold
    from lfd_nemo.video import read_video

    setting, objects = _tabletop()
    positive, negatives = setting.training_videos(OBJECT, objects)
    visible = load_ground_truth(setting.ground_truth).objects[OBJECT].visible
    demos, _ = read_demo_ends(sorted((ROOT / "demos" / "all_top_left").glob("*.mp4")))
    heap = np.concatenate([d.last_frames[:1] for d in demos])
    pos = read_video(positive)
    negs = [read_video(n) for n in negatives]
    idx = evenly(len(pos), 300)
    masks = foreground_masks(pos.frames)[idx]
    parts = [small_parts(foreground_masks(v.frames)) for v in negs]
    cluttered = {
        k: pasted(pos.frames[idx], masks, parts, [v.frames for v in negs], k, seed=0)
        for k in (1, 3)
    }
    neg_frames = np.concatenate([v.frames[evenly(len(v), max(1, 300 // len(negs)))] for v in negs])
    rows = []
    for seed in seeds:
        cfg = TrainConfig.from_dict({"seed": seed, **variant})
        det, cached = train_cached(positive, negatives, cfg, cache, OBJECT)
        if not cached:
            raise SystemExit(f"cable (seed {seed}) was not in the cache: run 'train' first")
        neg_conf = det.detect(neg_frames).confidence
        row: dict = {
            "seed": seed,
            "cable": variant,
            "threshold": round(det.threshold, 2),
            "heap": [round(float(c), 1) for c in det.detect(heap).confidence],
        }
        test = det.detect_video(setting.test_video).confidence[: len(visible)]
        row["own"] = presence(det.threshold, test, visible, neg_conf)
        for k, frames in cluttered.items():
            conf = det.detect(frames).confidence
            t, balanced = calibrate_threshold(conf, neg_conf)
            row[f"clutter{k}"] = {
                "median": round(float(np.median(conf)), 1),
                "p5": round(float(np.percentile(conf, 5)), 1),
                "threshold": round(t, 2),
                "balanced_accuracy": round(balanced, 3),
                **presence(t, test, visible, neg_conf),
            }
        # the tasks with the cable's threshold from three pastes (the others' kept)
        scored = score_draw(seed, variant, cache, threshold=row["clutter3"]["threshold"])
        row["tasks_clutter3"] = {t: scored[t] for t in ("cow_top", "all_top_left")}
        rows.append(row)
        print(json.dumps(row), flush=True)
    return rows


def presence_of_settings(
    seeds: Sequence[int], variant: dict, cache: Path, settings: Sequence[str]
) -> list[dict]:
    """Every cached detector of ``settings`` (``variant``'s config): its presence decisions
    on its setting's test video against the object's visibility."""
    from benchmarks.accuracy import demo_settings, train_cached
    from benchmarks.baselines import load_ground_truth
    from lfd_nemo.train import TrainConfig

    rows = []
    for key in settings:
        setting = demo_settings(ROOT)[key]
        truth = load_ground_truth(setting.ground_truth)
        objects = list(truth.objects)
        for seed in seeds:
            cfg = TrainConfig.from_dict({"seed": seed, **variant})
            for obj in objects:
                positive, negatives = setting.training_videos(obj, objects)
                det, cached = train_cached(positive, negatives, cfg, cache, obj)
                if not cached:
                    raise SystemExit(f"{key} {obj} (seed {seed}) is not in the cache")
                visible = truth.objects[obj].visible
                conf = det.detect_video(setting.test_video).confidence[: len(visible)]
                p = presence(det.threshold, conf, visible[: len(conf)])
                rows.append({"setting": key, "object": obj, "seed": seed, "config": variant, **p})
                print(json.dumps(rows[-1]), flush=True)
    return rows


def main(argv: Sequence[str] | None = None) -> int:
    import torch

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("mode", choices=("train", "calibrate", "presence"))
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    parser.add_argument("--cache-dir", type=Path, required=True)
    parser.add_argument("--variant", default="", help="calibrate, presence: config overrides")
    parser.add_argument("--out", type=Path, required=True, help="JSON lines, appended")
    parser.add_argument("--settings", nargs="+", default=["tabletop", "bin"], help="presence")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    if args.mode == "calibrate":
        rows = calibrate(args.seeds, parse_variant(args.variant), args.cache_dir)
    elif args.mode == "presence":
        variant = parse_variant(args.variant)
        rows = presence_of_settings(args.seeds, variant, args.cache_dir, args.settings)
    else:
        rows = []
        for seed in args.seeds:
            for cable in ({}, CLUTTER):  # the default's cable (cached), then clutter's
                tabletop = record_one("tabletop", OBJECT, seed, cable, args.cache_dir)
                row = {**score_draw(seed, cable, args.cache_dir), "tabletop": tabletop}
                rows.append(row)
                print(json.dumps(row), flush=True)
    with args.out.open("a") as f:
        for row in rows:
            f.write(json.dumps(row) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
