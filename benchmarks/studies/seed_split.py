"""The study behind `extent_readout.split_seed`: the hand holding the object in its mask.

On the tabletop test video the hand reaches in and holds each object in turn. The extent
head puts some mask on the hand and arm touching the object, less surely than on the
object, so the part above `extent_readout.MASK_LEVEL` at the peak (the seed) can be the
object and the arm together, reaching the frame's edge, and its centroid lies towards the
arm. No later rule catches it: the size limit applied to the grown part only, and the seed
was taken whole. `split_seed` cuts a seed larger than `GROWTH_LIMIT` times the object's
typical size down to the part at the peak at the lowest of `SPLIT_LEVELS` where it fits.
This scores the cached detectors of the seed records with and without it, training
nothing (`benchmarks.studies.cached`); settings and records as `part_join`. Variants:

- ``whole``: the seed is kept whole (the readout before 2026-12-18);
- ``any``: split into the part at the peak that fits, however small (the first try);
- ``split`` (the default): split into the part at the peak only where it is within the
  object's sizes (not below the typical size / `GROWTH_LIMIT`), else kept whole.

One-off (not in ``run_all``); records in ``benchmarks/studies/seed_split/records.jsonl``
(docs/method.md, "Splitting a seed larger than the object")::

    python -m benchmarks.studies.seed_split --seeds 0 1 2 3 4 --cache-dir CACHE --out FILE
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from benchmarks.studies import part_join
from lfd_nemo import extent_readout

VARIANTS = ("whole", "any", "split")
SPLIT_LEVELS = extent_readout.SPLIT_LEVELS
SPLIT_SEED = extent_readout.split_seed


def _split_any(prob, seed, peak, size):
    """The first try: the part at the peak at the lowest level where it fits, however small."""
    for level in SPLIT_LEVELS:
        _, labels = cv2.connectedComponents((seed & (prob > level)).astype(np.uint8), 8)
        part = extent_readout._part_at(labels, prob, peak)
        if part is None:
            break
        if extent_readout._fits(extent_readout.mask_box(part), size, extent_readout.GROWTH_LIMIT):
            return part
    return seed


def score(setting: str, item: str, seed: int, variant: str, cache: Path, labels) -> dict | None:
    """One cached detector's record (or one draw's, for ``demos``) with one variant."""
    extent_readout.SPLIT_LEVELS = () if variant == "whole" else SPLIT_LEVELS
    extent_readout.split_seed = _split_any if variant == "any" else SPLIT_SEED
    try:
        return part_join.cached_row(setting, item, seed, variant, cache, labels)
    finally:
        extent_readout.SPLIT_LEVELS = SPLIT_LEVELS
        extent_readout.split_seed = SPLIT_SEED


def main(argv: Sequence[str] | None = None) -> int:
    return part_join.study_main("python -m benchmarks.studies.seed_split", VARIANTS, score, argv)


if __name__ == "__main__":
    sys.exit(main())
