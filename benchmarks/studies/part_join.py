"""The study behind `extent_readout.join_pieces` (issue 13): an object the head sees in pieces.

On the real clip the extent head is sure of an unseen visitor's head and legs but not of a
light shirt on the white wall between them, so the part at the location map's peak is one
piece and the centre reported is the head's or the legs'. `join_pieces` lets a part too
small to be the whole object gather the head's other pieces that fit with it in
`extent_readout.GROWTH_LIMIT` times the object's typical size, nearest first. This scores
the cached detectors of the seed records with each rule for "too small", training nothing:
every detector must be in the cache (`benchmarks.seeds`). The location map and presence do
not change, only the part read out. Variants:

- ``alone``: nothing joined (`join_pieces` replaced by the identity);
- ``both``: a part smaller than the typical size in height and width joins (the first rule,
  2026-12-17 19:00-21:00 UTC);
- ``either``: a part smaller than the typical size in height or width joins;
- ``joined`` (the default): a part below ``1 / GROWTH_LIMIT`` times the typical size in
  height or width joins, the sizes the object takes being its typical size divided by and
  times `GROWTH_LIMIT`.

Settings: the real clip on every split of `benchmarks.real_study.SPLITS` (distance to the
person's centre, box IoU), the tabletop and bin test videos (distance, box IoU against the
rendered segmentation), and ``demos``: each seed's tabletop draw through the product's goal
and reward code on both bundled tasks (`benchmarks.demo_study.record_draw`).

One-off (not in ``run_all``); the records are in ``benchmarks/studies/part_join/``
(docs/method.md, "Joining an object's pieces"): ``records.jsonl`` from this script, and
``grid.jsonl`` from the prototype of the ``both`` rule, whose variant ``[below, limit,
centre]`` joined parts smaller than ``below`` times the typical size (height and width)
within ``limit`` times it, and read the centre of a joined part at its box's centre
(``box``) or its probability-weighted centroid (``mass``); ``[0.0, ...]`` is the readout
without joining::

    python -m benchmarks.studies.part_join --seeds 0 1 2 3 4 --cache-dir CACHE --out FILE
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from lfd_nemo import extent_readout

VARIANTS = ("alone", "both", "either", "joined")
JOIN_PIECES = extent_readout.join_pieces


def _alone(part, weak, strong, size):
    return part


def _smaller_than_typical(in_both: bool):
    """`join_pieces` with "too small" read as smaller than the typical size itself, in both
    directions or in either."""

    def join(part, weak, strong, size):
        r0, c0, r1, c1 = extent_readout.mask_box(part)
        smaller = (r1 - r0 + 1 < size[0], c1 - c0 + 1 < size[1])
        if not (all(smaller) if in_both else any(smaller)):
            return part
        return extent_readout.gather_pieces(part, weak, strong, size)

    return join


def score(setting: str, item: str, seed: int, variant: str, cache: Path, labels) -> dict | None:
    """One cached detector's record (or one draw's, for ``demos``) with one variant."""
    # object_part looks join_pieces up in its module at every call
    extent_readout.join_pieces = {
        "alone": _alone,
        "both": _smaller_than_typical(in_both=True),
        "either": _smaller_than_typical(in_both=False),
        "joined": JOIN_PIECES,
    }[variant]
    try:
        return cached_row(setting, item, seed, variant, cache, labels)
    finally:
        extent_readout.join_pieces = JOIN_PIECES


def cached_row(
    setting: str, item: str, seed: int, variant: str, cache: Path, labels
) -> dict | None:
    """One cached detector's record in the readout studies' format (None: not cached), with
    the readout as it is set now."""
    from benchmarks import demo_study, real_study, seed_study
    from benchmarks.studies.cached import NotCached

    try:
        if setting == "real":
            r = real_study.record_one(labels, item, seed, {}, cache)
        elif setting == "demos":
            r = demo_study.record_draw(seed, {}, cache, 1)
        else:
            r = seed_study.record_one(setting, item, seed, {}, cache)
    except NotCached:
        return None
    if setting == "demos":
        t = r["tasks"]
        return {
            "setting": setting,
            "variant": variant,
            "seed": seed,
            **{f"{k}_last": v["success_last"] for k, v in t.items()},
            "first": sum(v["success_first"] for v in t.values()),
            "exact": all(v["exact"] for v in t.values()),
            "goal_px": {k: v["goal_px"] for k, v in t.items()},
        }
    keep = ("split", "object", "seed", "error", "worst_visitor", "inside", "iou")
    return {"setting": setting, "variant": variant, **{k: r[k] for k in keep if k in r}}


def summary(rows: Sequence[dict], variants: Sequence[str] = VARIANTS) -> list[dict]:
    """Per setting and variant: the figures of issue 13's targets."""
    out = []
    for setting in sorted({r["setting"] for r in rows}):
        for variant in variants:
            sel = [r for r in rows if r["setting"] == setting and r["variant"] == variant]
            if not sel:
                continue
            row: dict = {"setting": setting, "variant": variant, "n": len(sel)}
            if setting == "demos":
                goal = [px for r in sel for t in r["goal_px"].values() for px in t.values()]
                row |= {
                    "cow_top_last": sum(r["cow_top_last"] for r in sel),
                    "all_top_left_last": sum(r["all_top_left_last"] for r in sel),
                    "first": sum(r["first"] for r in sel),
                    "exact": all(r["exact"] for r in sel),
                    "goal_px_max": max(goal),
                }
            else:
                err = np.array([r["error"] for r in sel])
                row |= {
                    "error_mean": round(float(err.mean()), 3),
                    "error_worst": float(err.max()),
                    "iou_mean": round(float(np.mean([r["iou"] for r in sel])), 4),
                }
                if setting == "real":
                    row["inside_min"] = min(r["inside"] for r in sel)
            out.append(row)
    return out


def study_main(prog: str, variants: Sequence[str], score, argv: Sequence[str] | None) -> int:
    """The command line of a readout study over every setting (`benchmarks.studies.cached`):
    ``score(setting, item, seed, variant, cache, labels)`` per variant, `summary` after."""
    from benchmarks.studies import cached

    parser = argparse.ArgumentParser(prog=prog)
    settings = ["real", "tabletop", "bin", "demos"]
    cached.add_arguments(parser, settings, settings)
    args = parser.parse_args(argv)
    return cached.run(parser, args, variants, score, lambda rows: summary(rows, variants))


def main(argv: Sequence[str] | None = None) -> int:
    return study_main("python -m benchmarks.studies.part_join", VARIANTS, score, argv)


if __name__ == "__main__":
    sys.exit(main())
