"""The study behind `extent_readout.EDGE_INSET` (issue 13): where a part's box edges run.

The extent head's part is a set of network cells, and its outermost cells are only partly the
object (a cell joins the motion mask once the object changes its colour enough). Boxes drawn
around those cells (inset 0) are too large; through their centres (inset 0.5 cell) is where
the object's edge lies on average. This scores the trained detectors of the seed records with
several insets, training nothing: every detector must be in the cache (the seed records'
cache, `benchmarks.seeds`). Only the box changes with the inset; the centre (the part's
probability-weighted centroid) and the presence do not.

Settings: the tabletop and bin test videos (box IoU against the rendered segmentation's
box) and the real clip on every split of `benchmarks.real_study.SPLITS` (IoU against the
person's box).

One-off (not in ``run_all``); the record it made is in ``benchmarks/studies/box_edges/``
(docs/method.md, "Box edges through the outermost cells' centres")::

    python -m benchmarks.studies.box_edges --seeds 0 1 2 3 4 --cache-dir CACHE --out FILE
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from lfd_nemo import extent_readout

INSETS = (0.0, 0.25, 0.5, 0.75)


class NotCached(RuntimeError):
    """The study scores trained detectors only."""


def _refuse_training(*args, **kwargs):
    raise NotCached("a detector of the study is not in the cache")


def _maps_once(maps):
    """`Detector._maps` that reuses the last detector's maps of the same frames: the insets
    only change the readout, so the network runs once per detector, not once per inset."""
    last: dict = {}

    def cached(self, frames, with_extent=True):
        if self.metadata.get("fingerprint") is None:  # no name to know it by: run it
            return maps(self, frames, with_extent)
        key = (
            self.metadata.get("fingerprint"),
            with_extent,
            frames.shape,
            hashlib.blake2b(np.ascontiguousarray(frames).data).hexdigest(),
        )
        if key not in last:
            last.clear()
            last[key] = maps(self, frames, with_extent)
        return last[key]

    return cached


def score(setting: str, item: str, seed: int, inset: float, cache: Path, labels) -> dict | None:
    """One cached detector's record (`seed_study` / `real_study` fields) at one inset."""
    from benchmarks import real_study, seed_study

    extent_readout.EDGE_INSET = inset  # read_extent_at reads it from the module
    try:
        if setting == "real":
            r = real_study.record_one(labels, item, seed, {}, cache)
        else:
            r = seed_study.record_one(setting, item, seed, {}, cache)
    except NotCached:
        return None
    keep = ("split", "object", "seed", "error", "inside", "iou")
    return {"setting": setting, "inset": inset, **{k: r[k] for k in keep if k in r}}


def summary(rows: Sequence[dict]) -> list[dict]:
    """Per setting and inset: detectors, mean and worst box IoU, mean centre error."""
    out = []
    for setting in sorted({r["setting"] for r in rows}):
        for inset in sorted({r["inset"] for r in rows}):
            sel = [r for r in rows if r["setting"] == setting and r["inset"] == inset]
            iou = np.array([r["iou"] for r in sel])
            out.append(
                {
                    "setting": setting,
                    "inset": inset,
                    "detectors": len(sel),
                    "iou_mean": round(float(iou.mean()), 4),
                    "iou_worst": round(float(iou.min()), 4),
                    "error_mean": round(float(np.mean([r["error"] for r in sel])), 3),
                }
            )
    return out


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.studies.box_edges")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    parser.add_argument("--insets", type=float, nargs="+", default=list(INSETS))
    parser.add_argument(
        "--settings", nargs="+", choices=("tabletop", "bin", "real"), default=["tabletop", "real"]
    )
    parser.add_argument("--cache-dir", type=Path, required=True)
    parser.add_argument("--out", type=Path, help="append JSON lines here")
    parser.add_argument("--summary", type=Path, help="only summarise these records")
    args = parser.parse_args(argv)
    if args.summary:
        rows = [json.loads(line) for line in args.summary.read_text().splitlines() if line]
        for row in summary(rows):
            print(json.dumps(row))
        return 0

    import torch

    import lfd_nemo.train
    from benchmarks.accuracy import demo_settings
    from benchmarks.baselines import load_ground_truth
    from benchmarks.real_clip import label_clip
    from benchmarks.real_study import SPLITS
    from lfd_nemo.detector import Detector

    torch.set_num_threads(1)
    # train_cached imports train_detector from lfd_nemo.train when it has to train
    lfd_nemo.train.train_detector = _refuse_training
    Detector._maps = _maps_once(Detector._maps)
    root = Path(__file__).resolve().parents[2]
    labels = label_clip() if "real" in args.settings else None
    items = {"real": list(SPLITS)}
    for key in ("tabletop", "bin"):
        if key in args.settings:
            items[key] = list(load_ground_truth(demo_settings(root)[key].ground_truth).objects)
    rows = []
    for setting in args.settings:
        for seed in args.seeds:
            for item in items[setting]:
                for inset in args.insets:
                    row = score(setting, item, seed, inset, args.cache_dir, labels)
                    if row is None:
                        print(f"# not cached: {setting} {item} seed {seed}", file=sys.stderr)
                        break
                    rows.append(row)
                    print(json.dumps(row), flush=True)
                    if args.out:
                        args.out.parent.mkdir(parents=True, exist_ok=True)
                        with args.out.open("a") as fh:
                            fh.write(json.dumps(row) + "\n")
    for row in summary(rows):
        print(json.dumps(row))
    return 0


if __name__ == "__main__":
    sys.exit(main())
