"""The study behind `extent_readout.crop_seed`: a seed larger than the object that no level splits.

`extent_readout.split_seed` cuts a seed (the head's cells above `MASK_LEVEL` at the peak)
larger than `GROWTH_LIMIT` times the object's typical size down to the part at the peak at
the first of `SPLIT_LEVELS` where it fits. Where the head is as sure of the neighbour as of
the object, no level separates them: seed 2's cow in ``all_top_left`` demo_08, whose seed
holds the marker lying against it (mask above 0.95 on both), was read 23 px off with the
seed kept whole. This scores the cached detectors of the seed records (training nothing,
`benchmarks.studies.cached`) with three answers for such a seed:

- ``whole``: kept whole (the readout before 2026-12-18 03:00 UTC);
- ``regress``: the mask is not trusted; the centre and box come from the head's regression
  at the peak, as where no seed is found (`extent_readout.read_extent_at`);
- ``crop_any``: cut to the window of `GROWTH_LIMIT` times the typical size that holds the
  peak and the most of the seed's probability (`extent_readout.window_at`), wherever the
  seed is taller or wider than that (the first try);
- ``crop`` (the default, `extent_readout.crop_seed`): the same cut, only where the seed's
  box is also larger in area than `GROWTH_LIMIT` squared times the typical box's (an object
  turned from how its training video showed it is taller or wider, not larger).

One-off (not in ``run_all``); settings and records as `benchmarks.studies.part_join`
(records in ``benchmarks/studies/oversize_seed/records.jsonl``; docs/method.md, "Cropping a
seed no level splits")::

    python -m benchmarks.studies.oversize_seed --seeds 0 1 2 3 4 --cache-dir CACHE --out FILE
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from benchmarks.studies import part_join
from lfd_nemo import extent_readout as er

VARIANTS = ("whole", "regress", "crop_any", "crop")
CROP_SEED, OBJECT_PART = er.crop_seed, er.object_part


def _keep(prob, seed, peak, size):
    """The seed kept whole (the readout before `crop_seed`)."""
    return seed


def _crop_any(prob, seed, peak, size):
    """The cut wherever the seed does not fit, larger in area or not."""
    cut = er.window_at(prob, seed, peak, size)
    return cut if cut.any() else seed


def _object_part_regress(prob, peak, weak_level=er.MASK_LEVEL, size=None):
    """`object_part` that reads no part (so the head's regression at the peak) where the
    seed is larger than the object and `split_seed` leaves it so."""
    if size is not None and size[0] > 0:
        count, strong = cv2.connectedComponents((prob > er.MASK_LEVEL).astype(np.uint8), 8)
        seed = er._part_at(strong, prob, peak) if count > 1 else None
        if seed is not None and not er._fits(er.mask_box(seed), size, er.GROWTH_LIMIT):
            seed = er.split_seed(prob, seed, peak, size)
            if not er._fits(er.mask_box(seed), size, er.GROWTH_LIMIT):
                return None
    return OBJECT_PART(prob, peak, weak_level, size)


def score(setting: str, item: str, seed: int, variant: str, cache: Path, labels) -> dict | None:
    """One cached detector's record (or one draw's, for ``demos``) with one variant."""
    er.crop_seed = {"whole": _keep, "crop_any": _crop_any}.get(variant, CROP_SEED)
    er.object_part = _object_part_regress if variant == "regress" else OBJECT_PART
    try:
        return part_join.cached_row(setting, item, seed, variant, cache, labels)
    finally:
        er.crop_seed, er.object_part = CROP_SEED, OBJECT_PART


def main(argv: Sequence[str] | None = None) -> int:
    return part_join.study_main("python -m benchmarks.studies.oversize_seed", VARIANTS, score, argv)


if __name__ == "__main__":
    sys.exit(main())
