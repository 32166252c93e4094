"""Does training the cable partly covered by the other objects fix its misses in
`all_top_left`? No.

Answer (2026-12-23, records in ``covered_cable/cable.jsonl``, seeds 0-4): present in 38 of
40 last frames against the default's 37 (seed 1's demo_06 passes; demo_08 still misses at
seeds 1 and 3, nearer its bar); tabletop error 1.13 % mean against 1.24 %, better on seeds
2-4 and worse on 0 and 1 (docs/method.md, "What is left").

The cable's misses are in the heap at the end of a demo, where the others lie on and next
to it: found where it lies, but scored under its presence threshold. Its positive video
shows it whole. `benchmarks.studies.background_swap` put it over the negatives' scenes and
did not help; this study puts the others over it (issue 13's "training data in which the
object and its look-alikes appear together", the heap's way round). In every training pair
whose two frames both have a motion part that is the object (the extent head's motion
target), one small still part of a negative frame (`lfd_nemo.batches.small_parts`: another
object at rest, not the arm) is pasted over the object in each frame, moved so that its
centre lies at a random point within its own radius of the object's centre, the same part
and the same offset in both frames of the pair, so that it hides some of the object and at
most half of it in each (up to 8 draws of part and offset, else the pair stays as it is).
The pasted cells are "not the object" in the extent target, and the presence loss still
calls the frame positive.

Not a product option: the pastes live here, as a `lfd_nemo.batches.TrainingData` whose
training batches are covered (`CoveredData`), given to `lfd_nemo.train.train_detector` for
the run; everything else is the default's. Scored as `benchmarks.studies.background_swap`
scores its cables (`score_detector` of `benchmarks.studies.restart_choice`, plus the ends
in `cow_top`); the default's cables are `restart_choice`'s kept restarts.

One-off (not in ``run_all``), one thread per process::

    python -m benchmarks.studies.covered_cable --seeds 0 1 2 3 4 \\
        --out benchmarks/studies/covered_cable/cable.jsonl

About 8-10 minutes per seed.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from lfd_nemo.batches import TrainingData

ROOT = Path(__file__).resolve().parents[2]
OBJECT = "cable"
MAX_HIDDEN = 0.5  # a paste may hide at most this share of the object's cells
TRIES = 8  # draws of a part and an offset per pair before the pair is left uncovered


class CoveredData(TrainingData):
    """Training data whose training pairs get another object's still part pasted over the
    object (module docstring); validation batches are the default's."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        if self.targets is None:
            raise ValueError("the pastes need the extent head's motion targets (extent: true)")
        self._prepare_clutter()  # the negatives' small parts and the frames that have one
        self.pos_masks = None  # so the default's own clutter step stays off (cfg.clutter 0)
        self.cover_gen = torch.Generator().manual_seed(self.cfg.seed * 1000 + 78)
        self.covered = 0

    def batch(self, split, b, gen, clutter=False):  # noqa: ANN001 (TrainingData's)
        frames = super().batch(split, b, gen, clutter)
        pool = split.clutter_pool
        if not clutter or len(pool) == 0:  # validation and calibration: as the default's
            return frames
        out = frames.clone()
        # frames are [c0, c1, d0, d1, neg]: pair k of c is (k, b + k), of d is (2b + k, 3b + k)
        for i in [*range(b), *range(2 * b, 3 * b)]:
            masks = [frames[f, ..., 3] == 1 for f in (i, i + b)]
            if masks[0].any() and masks[1].any():
                self.covered += self._cover_pair(out, (i, i + b), masks, pool)
        return out

    def _cover_pair(self, out, pair, masks, pool) -> bool:  # noqa: ANN001
        """Paste one still part over both frames' object, at the same offset from its
        centre, hiding some of it and at most `MAX_HIDDEN` in each; up to `TRIES` draws."""
        g = self.cover_gen
        for _ in range(TRIES):
            v, t = pool[int(torch.randint(len(pool), (1,), generator=g))]
            part = self.neg_parts[v][t]
            py, px = torch.nonzero(part, as_tuple=True)
            if len(py) == 0:
                continue
            reach = float(np.sqrt(len(py) / np.pi)) + 2.0  # the part's radius and a margin
            angle, dist = (
                2 * np.pi * float(torch.rand(1, generator=g)),
                reach * float(torch.rand(1, generator=g)),
            )
            placed = []
            for m in masks:
                ys, xs = torch.nonzero(m, as_tuple=True)
                dy = round(
                    ys.float().mean().item() + dist * np.sin(angle) - py.float().mean().item()
                )
                dx = round(
                    xs.float().mean().item() + dist * np.cos(angle) - px.float().mean().item()
                )
                ty, tx = py + dy, px + dx
                inside = (ty >= 0) & (ty < m.shape[0]) & (tx >= 0) & (tx < m.shape[1])
                hidden = int(m[ty[inside], tx[inside]].sum())
                if hidden == 0 or hidden > MAX_HIDDEN * int(m.sum()):
                    break
                placed.append((ty[inside], tx[inside], py[inside], px[inside]))
            if len(placed) < 2:
                continue
            scene = self.negs[v][t]
            for f, (ty, tx, sy, sx) in zip(pair, placed, strict=True):
                out[f][ty, tx, :3] = scene[sy, sx]
                out[f][ty, tx, 3] = 0  # a pasted thing is not the object
            return True
        return False


def main(argv: list[str] | None = None) -> None:
    from benchmarks.studies.background_swap import train_scored
    from benchmarks.studies.restart_choice import append_record, study_parser

    args = study_parser(__doc__).parse_args(argv)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    for seed in args.seeds:
        append_record(args.out, train_scored(CoveredData, seed, args.object, "covered"))


if __name__ == "__main__":
    main()
