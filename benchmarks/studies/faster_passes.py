"""The study behind folding batch norms only for detection (`model.conv_bn`, 2026-12-18).

The residual sums and ReLUs run in place and, in eval mode, each batch norm can be folded
into its convolution. Folded logits differ from unfolded ones by float rounding (~1e-6).
Training's eval passes (the hard negatives' choice, validation) are near-ties at first, and
a rounding difference there changes the trained network. Folded in training, the cow's
validation loss was 1.776 against the previous code's 1.702. So only detection folds
(`model.mirror_mean_maps`), and training stays bit for bit the previous code's.

This trains one default detector of the demo world (``redraws`` off) and prints its time
and the fields that show whether training changed. Run it once per checkout (the previous
commit's and this one's, e.g. in a ``git worktree``), alternating, on an idle machine::

    OMP_NUM_THREADS=2 PYTHONPATH=CHECKOUT python -m benchmarks.studies.faster_passes cow OUT.pt

Record: ``benchmarks/studies/faster_passes/records.json`` (docs/benchmarks.md, "Faster
network passes"). Detection speed was measured with `benchmarks.detect_speed`
(``benchmarks/results/speed/faster_passes_2026-12-18_detect_ab.log``).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from benchmarks.accuracy import demo_settings
from lfd_nemo.train import train_detector
from lfd_nemo.train_config import TrainConfig

NAMES = ["cable", "cow", "cube", "marker", "phone"]  # the tabletop's objects


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("object", choices=NAMES)
    parser.add_argument("out", type=Path, help="where to save the detector (DET.pt)")
    args = parser.parse_args()
    positive, negatives = demo_settings()["tabletop"].training_videos(args.object, NAMES)
    t = time.perf_counter()
    det = train_detector(positive, negatives, TrainConfig(redraws=0))
    seconds = time.perf_counter() - t
    det.save(args.out)
    m = det.metadata
    fields = ("best_restart", "best_step", "agreement")
    print(
        json.dumps(
            {
                "object": args.object,
                "seconds": round(seconds, 1),
                "threshold": det.threshold,
                "val": m["val_losses"][-1],
                **{k: m[k] for k in fields},
            }
        )
    )


if __name__ == "__main__":
    main()
