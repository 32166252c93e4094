"""What a detection costs: `Detector.detect` frames/s with the point readout, with the extent
readout (the default since issue 13: centre and box) and with test-time mirroring (``tta``).

`benchmarks.train_speed` times the bare network; this times the whole ``detect`` call a user
or the reward function makes (resize, network, readout, presence) on the tabletop test
video's 320x240 frames, for one trained detector (``--detector``; default: the default
network untrained, with an untrained extent head), in one run, and prints the ratios.
Figures to read, not assertions: other processes on the machine slow them down.

    python -m benchmarks.detect_speed [--detector DET.pt] [--frames 1024] [--threads N]
"""

from __future__ import annotations

import argparse
import copy
import time
from pathlib import Path

import numpy as np
import torch

from lfd_nemo.detector import Detector
from lfd_nemo.model import SpatialEncoder
from lfd_nemo.train import TrainConfig
from lfd_nemo.video import read_video

ROOT = Path(__file__).resolve().parents[1]
VIDEO = ROOT / "demos" / "test" / "rearrange.mp4"


def detect_fps(det: Detector, batch: np.ndarray, frames: int = 1024) -> float:
    """Frames/s of ``det.detect`` on ``batch`` (``(B, H, W, 3) uint8``), repeated."""
    det.detect(batch[:16])  # warm-up: oneDNN primitive creation
    done, t = 0, time.perf_counter()
    while done < frames:
        det.detect(batch)
        done += len(batch)
    return done / (time.perf_counter() - t)


def variants(det: Detector) -> dict[str, Detector]:
    """The detector read out three ways: its map's point, its extent head, and with tta."""
    point = copy.deepcopy(det)
    point.model.extent = None
    tta = copy.deepcopy(det)
    tta.tta = True
    return {"point readout": point, "extent readout (default)": det, "extent + tta (4 views)": tta}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--detector", type=Path, help="a trained DET.pt (default: untrained)")
    parser.add_argument("--frames", type=int, default=1024, help="frames timed per setting")
    parser.add_argument("--threads", type=int, default=None, help="torch threads (default all)")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    if args.detector:
        det = Detector.load(args.detector)
    else:
        cfg = TrainConfig()
        torch.manual_seed(0)
        det = Detector(
            SpatialEncoder(cfg.depth, cfg.channels, extent=True), cfg.input_size((320, 240))
        )
    batch = read_video(VIDEO).frames[:256]
    fps = {name: detect_fps(d, batch, args.frames) for name, d in variants(det).items()}
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, 320x240 frames")
    for name, v in fps.items():
        print(f"detect, {name:26s} {v:7.1f} frames/s")
    point = fps["point readout"]
    print(
        "ratios to the point readout: " + ", ".join(f"{n} {point / v:.2f}x" for n, v in fps.items())
    )


if __name__ == "__main__":
    main()
