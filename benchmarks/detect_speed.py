"""What test-time mirroring (``tta``) costs: `Detector.detect` frames/s with and without it.

`benchmarks.train_speed` times the bare network; this times the whole ``detect`` call a user
or the reward function makes (resize, network, readout, presence) on 320x240 frames, for the
default network with the plain readout and with ``tta``, in one run, and prints the ratio.
Figures to read, not assertions: other processes on the machine slow them down.

    python -m benchmarks.detect_speed [--frames 1024] [--threads N]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from lfd_nemo.detector import Detector
from lfd_nemo.model import SpatialEncoder
from lfd_nemo.train import TrainConfig


def detect_fps(tta: bool, frames: int = 1024, size: tuple[int, int] = (320, 240)) -> float:
    """Frames/s of `Detector.detect` for the default network on ``size`` (w, h) RGB frames."""
    cfg = TrainConfig()
    torch.manual_seed(0)
    det = Detector(
        SpatialEncoder(cfg.depth, cfg.channels),
        cfg.input_size(size),
        precision=cfg.precision,
        tta=tta,
    )
    batch = np.random.default_rng(0).integers(0, 256, (256, size[1], size[0], 3), dtype=np.uint8)
    det.detect(batch[:16])  # warm-up: oneDNN primitive creation
    done, t = 0, time.perf_counter()
    while done < frames:
        det.detect(batch)
        done += len(batch)
    return done / (time.perf_counter() - t)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--frames", type=int, default=1024, help="frames timed per setting")
    parser.add_argument("--threads", type=int, default=None, help="torch threads (default all)")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    plain = detect_fps(False, args.frames)
    tta = detect_fps(True, args.frames)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, 320x240 frames")
    print(f"detect, plain readout: {plain:7.1f} frames/s")
    print(f"detect, tta (4 views): {tta:7.1f} frames/s")
    print(f"ratio plain/tta: {plain / tta:.2f}x")


if __name__ == "__main__":
    main()
