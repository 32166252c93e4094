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
(docs/method.md, "Box edges through the outermost cells' centres"), before an object's
pieces were joined (`benchmarks.studies.part_join`): run today, the parts are read with
them, and the real clip's rows differ from the record. The shared machinery is
`benchmarks.studies.cached`::

    python -m benchmarks.studies.box_edges --seeds 0 1 2 3 4 --cache-dir CACHE --out FILE
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from lfd_nemo import extent_readout

INSETS = (0.0, 0.25, 0.5, 0.75)


def score(setting: str, item: str, seed: int, inset: float, cache: Path, labels) -> dict | None:
    """One cached detector's record (`seed_study` / `real_study` fields) at one inset."""
    from benchmarks import real_study, seed_study
    from benchmarks.studies.cached import NotCached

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
    from benchmarks.studies import cached

    parser = argparse.ArgumentParser(prog="python -m benchmarks.studies.box_edges")
    cached.add_arguments(parser, ("tabletop", "bin", "real"), ["tabletop", "real"])
    parser.add_argument("--insets", type=float, nargs="+", default=list(INSETS))
    args = parser.parse_args(argv)
    return cached.run(parser, args, args.insets, score, summary)


if __name__ == "__main__":
    sys.exit(main())
