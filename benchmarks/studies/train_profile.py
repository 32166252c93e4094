"""Where a detector's training CPU time goes by operator on the fp32 machine, and how the
training step scales from one thread to two.

Issue 13 asks for <= 60 s per detector; `benchmarks.studies.fp32_floor` counted the
arithmetic and `benchmarks.studies.train_phases` timed the phases. This study asks the last
two questions: (1) would training the detectors side by side, one thread each, beat one
after another on two threads (only if two threads scale worse than 2x), and (2) is there an
operator outside the network's arithmetic worth removing? It times the default network's
training step (`benchmarks.train_speed`'s synthetic step) at one and two threads, and runs
one 120-step cow training (``restarts: 1``) under ``torch.profiler``, operators by self CPU
time.

    python -m benchmarks.studies.train_profile > benchmarks/studies/train_profile/record.txt
"""

from __future__ import annotations

import time

import torch
from torch.profiler import ProfilerActivity, profile

from benchmarks.accuracy import demo_settings
from benchmarks.studies.fp32_floor import NAMES, cpu_name
from benchmarks.train_speed import _train_step_seconds
from lfd_nemo.model import resolve_precision
from lfd_nemo.train import train_detector
from lfd_nemo.train_config import TrainConfig

ROUNDS = 4
SIDE_STEPS = 20  # training steps per job in `side_by_side`


def _job(threads: int, steps: int, size: tuple[int, int], precision: str) -> None:
    torch.set_num_threads(threads)
    cfg = TrainConfig()
    _train_step_seconds(cfg.depth, cfg.channels, size, precision, steps)


def side_by_side(size: tuple[int, int], precision: str) -> None:
    """The same work two ways, alternated: two one-thread processes side by side, each
    `SIDE_STEPS` steps, against one two-thread process of twice the steps."""
    import multiprocessing as mp

    ctx = mp.get_context("spawn")
    for _ in range(2):
        t = time.perf_counter()
        jobs = [ctx.Process(target=_job, args=(1, SIDE_STEPS, size, precision)) for _ in range(2)]
        for j in jobs:
            j.start()
        for j in jobs:
            j.join()
        both = time.perf_counter() - t
        t = time.perf_counter()
        one = ctx.Process(target=_job, args=(2, 2 * SIDE_STEPS, size, precision))
        one.start()
        one.join()
        alone = time.perf_counter() - t
        print(
            f"{2 * SIDE_STEPS} steps: two one-thread processes side by side {both:.1f} s, "
            f"one two-thread process {alone:.1f} s ({alone / both:.2f}x; process starts "
            "included)"
        )


def main() -> None:
    cfg = TrainConfig()
    size = cfg.input_size((320, 240))  # the demo world's frames, as benchmarks.train_speed
    precision = resolve_precision(cfg.precision)
    print(f"{cpu_name()}, torch {torch.__version__}, {precision}, {time.strftime('%Y-%m-%d')}")
    steps: dict[int, list[float]] = {1: [], 2: []}
    for _ in range(ROUNDS):  # alternated: the machine's speed drifts within minutes
        for threads in (1, 2):
            torch.set_num_threads(threads)
            steps[threads].append(_train_step_seconds(cfg.depth, cfg.channels, size, precision, 10))
    for threads, values in steps.items():
        print(f"training step, {threads} thread(s): " + ", ".join(f"{v:.3f}" for v in values))
    ratios = [a / b for a, b in zip(steps[1], steps[2], strict=True)]
    print(
        "two threads against one, per round: "
        + ", ".join(f"{r:.2f}x" for r in ratios)
        + " (2x: side by side is parity)"
    )
    side_by_side(size, precision)

    torch.optim.Adam([torch.zeros(1, requires_grad=True)])  # the one-time import
    positive, negatives = demo_settings()["tabletop"].training_videos("cow", NAMES)
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        t = time.perf_counter()
        train_detector(positive, negatives, TrainConfig(restarts=1))
        seconds = time.perf_counter() - t
    print(f"\none 120-step cow training (restarts: 1) under the profiler: {seconds:.1f} s")
    print(prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=20))


if __name__ == "__main__":
    main()
