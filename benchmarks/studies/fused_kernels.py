"""The study behind detection's fused convolutions (`model.conv_bn_relu`, 2026-12-24).

Detection folds each batch norm into its convolution; since 2026-12-24 each convolution of
an fp32 CPU pass also runs with its ReLU (and a block's residual sum) inside oneDNN's kernel
(``torch.ops.mkldnn._convolution_pointwise``), instead of separate passes over the
activations. This times ``Detector.detect`` with and without the fused kernels, in one
process, alternating round by round (the machine's speed drifts by 20 % and more between
runs, so separate runs do not resolve a 10 % change), and checks that the detections are
the same bit for bit::

    python -m benchmarks.studies.fused_kernels DET.pt [DET.pt ...] [--rounds 8]
    python -m benchmarks.studies.fused_kernels DET.pt [DET.pt ...] --equality-only

``--equality-only`` compares, without timing, the detections on every training video of
the demo world (what training's presence calibration and motion check detect on).

Per detector it prints the medians over rounds of frames/s on the wall clock and in CPU
time (``time.process_time``, both threads together: less sensitive to other machines'
load). Record: ``benchmarks/studies/fused_kernels/records.jsonl`` (docs/method.md, "Speed"), of
seed 0's default cable (trained by `benchmarks.studies.half_blocks`, 120x160, 3 blocks at
half size) and cow (from the seed records' cache, `benchmarks.seeds`), at 2 threads
(timing) and at 1 and 2 (``--equality-only``).
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np
import torch

from benchmarks.detect_speed import ROOT, VIDEO
from benchmarks.studies.restart_choice import emit_record
from lfd_nemo import model
from lfd_nemo.detector import Detector
from lfd_nemo.video import read_video

TRAINING_VIDEOS = ROOT / "demos" / "objects"  # the tabletop's object and hand-only videos


def rates(det: Detector, frames: np.ndarray, repeats: int = 2) -> tuple[float, float]:
    """Frames/s of ``det.detect`` on `frames`, on the wall clock and in CPU time."""
    det.detect(frames[:16])  # warm-up: oneDNN primitive creation
    wall, cpu = time.perf_counter(), time.process_time()
    for _ in range(repeats):
        det.detect(frames)
    n = repeats * len(frames)
    return n / (time.perf_counter() - wall), n / (time.process_time() - cpu)


def compare(det: Detector, frames: np.ndarray, rounds: int) -> dict:
    """Fused against unfused kernels on one detector: equality and the rounds' medians."""
    kernels = model._POINTWISE
    if kernels is None:
        raise SystemExit("this torch's oneDNN has no fused convolution kernels")
    same = same_detections(det, frames)
    try:
        timed: dict[str, list[tuple[float, float]]] = {"unfused": [], "fused": []}
        for _ in range(rounds):
            for name, k in (("unfused", None), ("fused", kernels)):
                model._POINTWISE = k
                timed[name].append(rates(det, frames))
    finally:
        model._POINTWISE = kernels
    out: dict = {"bit_identical": same, "rounds": rounds}
    for name, values in timed.items():
        out[f"{name}_wall_fps"] = round(statistics.median(v[0] for v in values), 1)
        out[f"{name}_cpu_fps"] = round(statistics.median(v[1] for v in values), 1)
    out["wall_ratio"] = round(out["fused_wall_fps"] / out["unfused_wall_fps"], 3)
    out["cpu_ratio"] = round(out["fused_cpu_fps"] / out["unfused_cpu_fps"], 3)
    return out


def same_detections(det: Detector, frames: np.ndarray, size: tuple[int, int] | None = None) -> bool:
    """Whether `det`'s detections of `frames` are the same bit for bit with and without the
    fused kernels."""
    kernels = model._POINTWISE
    try:
        model._POINTWISE = None
        plain = det.detect(frames, size)
        model._POINTWISE = kernels
        fused = det.detect(frames, size)
    finally:
        model._POINTWISE = kernels
    return bool(
        np.array_equal(plain.xy, fused.xy)
        and np.array_equal(plain.box, fused.box)
        and np.array_equal(plain.confidence, fused.confidence)
    )


def training_videos_equal(det: Detector) -> dict[str, bool]:
    """`same_detections` on each of the demo world's training videos, at `det`'s size."""
    out = {}
    for path in sorted(TRAINING_VIDEOS.glob("*.mp4")):
        video = read_video(path, det.input_size)
        out[path.stem] = same_detections(det, video.frames, video.original_size)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("detectors", type=Path, nargs="+", help="trained DET.pt files")
    parser.add_argument("--rounds", type=int, default=8)
    parser.add_argument("--frames", type=int, default=256, help="test-video frames per call")
    parser.add_argument("--out", type=Path, help="append the records here (JSON lines)")
    parser.add_argument(
        "--equality-only", action="store_true", help="compare on the training videos, no timing"
    )
    args = parser.parse_args()
    frames = read_video(VIDEO).frames[: args.frames]
    for path in args.detectors:
        det = Detector.load(path)
        record = {
            "detector": path.name,
            "input_size": list(det.input_size),
            "half_blocks": det.model.half_blocks,
            "threads": torch.get_num_threads(),
            "date": time.strftime("%Y-%m-%d"),
        }
        if args.equality_only:
            record["training_videos_bit_identical"] = training_videos_equal(det)
        else:
            record.update(compare(det, frames, args.rounds))
        emit_record(record, args.out)


if __name__ == "__main__":
    main()
