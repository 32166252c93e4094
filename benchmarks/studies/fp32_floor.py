"""How far the fp32 machine is from issue 13's speed targets: the arithmetic of one detector.

Issue 13 asks for <= 60 s per detector in a cold ``lfd-nemo extract tasks/cow_top.yaml``.
The targets were set, and met, on a CPU with native bf16 (AMX); the development machine of
the later sessions (an AMD EPYC, AVX2) has none and runs fp32. This study asks whether any
faster code could reach them there without changing what is computed:

1. **Peak**: the machine's fp32 rate on a large matrix product (``torch.mm``, 2048^3),
   about the best a CPU kernel reaches here.
2. **Convolution**: one of the network's 16-channel 3x3 convolutions on a training
   minibatch's shape (50 frames at 60x80, channels_last), forward and forward+backward.
3. **Detector**: every floating-point operation of training the default cow detector of
   the demo world, counted by ``torch.utils.flop_counter.FlopCounterMode`` (convolutions
   and matrix products, forward and backward), and the same training timed without the
   counter. ``FLOPs / peak`` is the time a detector takes even if every operation ran at
   the matrix product's rate.

    OMP_NUM_THREADS=2 python -m benchmarks.studies.fp32_floor \
        --out benchmarks/studies/fp32_floor/record.json

Record: ``benchmarks/studies/fp32_floor/record.json`` (docs/method.md, "Speed").
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import torch
from torch.utils.flop_counter import FlopCounterMode

from benchmarks.accuracy import demo_settings
from lfd_nemo.model import resolve_precision
from lfd_nemo.train import train_detector
from lfd_nemo.train_config import TrainConfig

NAMES = ["cable", "cow", "cube", "marker", "phone"]  # the tabletop's objects


def best_seconds(fn, repeats: int) -> float:
    """The fastest of `repeats` calls of `fn` (after one warm-up call), s."""
    fn()
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def matmul_gflops(n: int = 2048, repeats: int = 5) -> float:
    """fp32 rate of an ``n x n`` matrix product, GFLOP/s (``2 n^3`` operations)."""
    a, b = torch.randn(n, n), torch.randn(n, n)
    return 2 * n**3 / best_seconds(lambda: a @ b, repeats) / 1e9


def conv_gflops(frames: int = 50, size: tuple[int, int] = (60, 80), repeats: int = 10):
    """fp32 rates of a 16 -> 16 3x3 convolution, forward and forward+backward, GFLOP/s."""
    conv = torch.nn.Conv2d(16, 16, 3, padding=1, bias=False).to(memory_format=torch.channels_last)
    x = torch.randn(frames, 16, *size).contiguous(memory_format=torch.channels_last)
    x.requires_grad_(True)
    forward_flops = 2 * frames * size[0] * size[1] * 16 * 16 * 9

    def forward() -> None:
        with torch.no_grad():
            conv(x)

    def both() -> None:
        conv(x).sum().backward()  # input and weight gradients: twice the forward's operations

    return (
        forward_flops / best_seconds(forward, repeats) / 1e9,
        3 * forward_flops / best_seconds(both, repeats) / 1e9,
    )


def train(name: str, count: bool) -> tuple[float, float | None]:
    """Seconds to train the default detector of `name`, and its FLOPs when `count`."""
    positive, negatives = demo_settings()["tabletop"].training_videos(name, NAMES)
    t = time.perf_counter()
    if count:
        with FlopCounterMode(display=False) as counter:
            train_detector(positive, negatives, TrainConfig())
        return time.perf_counter() - t, float(counter.get_total_flops())
    train_detector(positive, negatives, TrainConfig())
    return time.perf_counter() - t, None


def cpu_name() -> str:
    """The CPU's model name (Linux), else what `platform` knows."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--object", default="cow", choices=NAMES)
    parser.add_argument("--out", type=Path, help="write the record here (JSON)")
    args = parser.parse_args()

    peak = matmul_gflops()
    print(f"matrix product: {peak:.0f} GFLOP/s", flush=True)
    fwd, both = conv_gflops()
    print(f"16-channel conv, training shape: forward {fwd:.0f}, +backward {both:.0f} GFLOP/s")
    seconds, _ = train(args.object, count=False)
    print(f"train {args.object}: {seconds:.1f} s", flush=True)
    counted_seconds, flops = train(args.object, count=True)
    assert flops is not None
    floor = flops / (peak * 1e9)
    print(
        f"train {args.object}: {flops / 1e12:.2f} TFLOP, {flops / seconds / 1e9:.0f} GFLOP/s "
        f"achieved; at the matrix product's rate {floor:.1f} s"
    )
    record = {
        "object": args.object,
        "threads": torch.get_num_threads(),
        "precision": resolve_precision("auto"),
        "machine": f"{platform.machine()}, {cpu_name()}",
        "torch": torch.__version__,
        "date": time.strftime("%Y-%m-%d"),
        "matmul_gflops": round(peak, 1),
        "conv_forward_gflops": round(fwd, 1),
        "conv_forward_backward_gflops": round(both, 1),
        "train_s": round(seconds, 1),
        "train_counted_s": round(counted_seconds, 1),
        "train_tflop": round(flops / 1e12, 3),
        "achieved_gflops": round(flops / seconds / 1e9, 1),
        "floor_s": round(floor, 1),
    }
    print(json.dumps(record, indent=1))
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(record, indent=1) + "\n")


if __name__ == "__main__":
    main()
