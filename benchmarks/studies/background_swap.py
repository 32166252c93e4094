"""Does training the cable on its own moving parts pasted into the negatives' scenes fix
its misses in `all_top_left`? No.

Answer (2026-12-23, records in ``background_swap/cable.jsonl``, seeds 0-4): the cable is
present in 38 of 40 last frames against the 90x120 default's 37 (seed 1's demo_06 passes,
demo_08 still misses at seeds 1 and 3); its tabletop error is 1.14 % mean against 1.24 %, but worse
on four seeds of five (seed 4 alone gains, 1.90 to 0.86 %). The swap lowers the cable's
confidence everywhere, and its presence threshold with it, so the heap's cable is no nearer
its bar (docs/method.md, "What is left").

The cable's misses are in the heap at the end of a demo: found where it lies but scored
under its presence threshold, which its negatives' look-alikes (the phone's black screen)
set high. Its positive video never shows it next to those look-alikes. This study tries a
label-free way to show it that (issue 13's "training data in which the object and its
look-alikes appear together"): in a share of the training's positive pairs, everything but
the object is replaced by one negative frame, the same for both frames of the pair. The
object is where its motion target says so (`lfd_nemo.motion.motion_targets`: the one part
that moves, whole and alone, of the object's typical size), dilated by one pixel; pairs
where either frame has no such part are left as they are. So the variation, slowness and
presence losses see the cable moving over the phone's and the others' scenes, and the
presence loss sees those same scenes without it as negatives.

Not a product option: the swap lives here, as a `lfd_nemo.batches.TrainingData` whose
training batches are swapped (`SwappedData`), given to `lfd_nemo.train.train_detector`
for the run; everything else is the default's (restarts, redraw, extent head,
calibration). Scored as `benchmarks.studies.restart_choice` scores a restart
(`score_detector`: tabletop error and box IoU, the cable's presence and distance at both
ends of each `all_top_left` demo), plus its ends in `cow_top`, where it must not move (a
cable that moves 10 px on average would make it relevant there). The default's cables are
that study's kept restarts (``restart_choice/cable.jsonl``, same code, same seeds).

One-off (not in ``run_all``), one thread per process::

    python -m benchmarks.studies.background_swap --seeds 0 1 2 3 4 --share 0.5 \\
        --out benchmarks/studies/background_swap/cable.jsonl

About 8-10 minutes per seed.
"""

from __future__ import annotations

import time
from pathlib import Path

import cv2
import numpy as np
import torch

from lfd_nemo.batches import TrainingData

ROOT = Path(__file__).resolve().parents[2]
OBJECT = "cable"


class SwappedData(TrainingData):
    """Training data whose training batches have the negatives' scenes behind the object in
    a share `share` of the positive pairs (module docstring); validation batches are the
    default's."""

    share = 0.5

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        if self.targets is None:
            raise ValueError("the swap needs the extent head's motion targets (extent: true)")
        kernel = np.ones((3, 3), np.uint8)
        obj = (self.targets.numpy() == 1).astype(np.uint8)
        self.object_masks = torch.from_numpy(
            np.stack([cv2.dilate(m, kernel) > 0 for m in obj]) if len(obj) else obj > 0
        )
        self.swap_gen = torch.Generator().manual_seed(self.cfg.seed * 1000 + 77)
        self.swapped = 0

    def batch(self, split, b, gen, clutter=False):  # noqa: ANN001 (TrainingData's)
        frames = super().batch(split, b, gen, clutter)
        if not clutter:  # validation and calibration: as the default's
            return frames
        # frames are [c0, c1, d0, d1, neg]: pair k of c is (k, b + k), of d is (2b + k, 3b + k)
        masks = frames[: 4 * b, ..., 3] == 1
        first = torch.cat([torch.arange(b), 2 * b + torch.arange(b)])
        second = first + b
        chosen = torch.rand(2 * b, generator=self.swap_gen) < self.share
        neg_idx = self._negative_indices(split, 2 * b, self.swap_gen)
        out = frames.clone()
        for k in torch.nonzero(chosen).flatten().tolist():
            i, j = int(first[k]), int(second[k])
            if not (masks[i].any() and masks[j].any()):
                continue
            v, t = neg_idx[k]
            scene = self.negs[v][t]
            for f in (i, j):
                keep = self._dilated(masks[f])
                out[f][~keep, :3] = scene[~keep]
                out[f][~keep, 3] = 0  # the scene is not the object
            self.swapped += 1
        return out

    @staticmethod
    def _dilated(mask: torch.Tensor) -> torch.Tensor:
        m = cv2.dilate(mask.numpy().astype(np.uint8), np.ones((3, 3), np.uint8))
        return torch.from_numpy(m > 0)


def train_scored(
    data: type[TrainingData],
    seed: int,
    obj: str,
    count: str | None,
    config: dict | None = None,
    save: Path | None = None,
) -> dict:
    """Train `obj`'s default detector at `seed` with `data` as its training data (a
    `TrainingData` subclass, put in `lfd_nemo.train` for the run) and score it as the
    module docstring says; `count`: the attribute of `data` that counts its changed pairs,
    recorded per draw (None: none); `config`: `TrainConfig` fields other than the
    default's; `save`: where to save the detector (None: nowhere)."""
    from benchmarks.accuracy import demo_settings
    from benchmarks.baselines import load_ground_truth
    from benchmarks.studies.restart_choice import demo_ends, score_detector
    from lfd_nemo import train
    from lfd_nemo.train_config import TrainConfig

    torch.set_num_threads(1)
    setting = demo_settings(ROOT)["tabletop"]
    truth = load_ground_truth(setting.ground_truth)
    positive, negatives = setting.training_videos(obj, list(truth.objects))
    made: list[TrainingData] = []

    class Data(data):  # type: ignore[misc, valid-type]
        def __init__(self, *args, **kwargs) -> None:
            super().__init__(*args, **kwargs)
            made.append(self)

    original, train.TrainingData = train.TrainingData, Data
    t0 = time.perf_counter()
    try:
        cfg = TrainConfig.from_dict({**(config or {}), "seed": seed})
        det = train.train_detector(positive, negatives, cfg)
    finally:
        train.TrainingData = original
    seconds = time.perf_counter() - t0
    if save is not None:
        det.save(save)
    meta = det.metadata
    return {
        "object": obj,
        "seed": seed,
        **({f"{count}_pairs": [getattr(d, count) for d in made]} if count else {}),
        "input_size": list(det.input_size),
        "threshold": round(det.threshold, 3),
        "balanced_accuracy": meta.get("calibration", {}).get("balanced_accuracy"),
        "agreement": meta.get("agreement"),
        "draws": meta.get("draws"),
        **score_detector(det, obj),
        "cow_top_ends": demo_ends(det, obj, "cow_top"),
        "seconds": round(seconds, 1),
    }


def main(argv: list[str] | None = None) -> None:
    from benchmarks.studies.restart_choice import append_record, study_parser

    parser = study_parser(__doc__)
    parser.add_argument("--share", type=float, default=0.5)
    args = parser.parse_args(argv)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    SwappedData.share = args.share
    for seed in args.seeds:
        record = train_scored(SwappedData, seed, args.object, "swapped")
        append_record(args.out, {**record, "share": args.share})


if __name__ == "__main__":
    main()
