"""Peak memory of a detector's training against its input size: the constants of
`TrainConfig.training_bytes`, which refuses a training that cannot fit before it starts.

A training at 240x320 was found (2026-12-24, a hostile-input review) to be ended by Linux's
out-of-memory killer without a word, since Python's `MemoryError` never comes where memory
is overcommitted. This study runs `lfd-nemo train` on the bundled cow's video (320x240) for
two steps, one restart, no redraws, at heights 60, 120 and 240 and, at 120, with 8 and 32
channels, depth 8 and batch size 5, and reads each run's peak resident memory
(``ru_maxrss`` of the child). Two steps are enough: the peak comes from the passes every
step and check makes, not from their count.

What it found (record.txt, and earlier runs of the same commands that day): the peak grows
with the input's pixels and, less than in proportion, with the channels. The same config
peaks differently from run to run, by up to a third (the default at 120x160: 4.2, 5.3 and
5.3 GB; at 240x320: 17.9, 20.2 and 20.9 GB; depth 8 at 120x160: 5.8 and 7.4), more than
depth and batch size change it. So the estimate is pixels times channels only, fitted to the
default's higher peaks: within 35 % of every recorded peak, a central value. A training near
the machine's limit may still be killed; one well over it, as the review's was, is refused.

    python -m benchmarks.studies.train_memory > benchmarks/studies/train_memory/record.txt
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from benchmarks.studies.fp32_floor import cpu_name
from lfd_nemo.train_config import TrainConfig

ROOT = Path(__file__).resolve().parents[2]
RUNS = [  # height and the config's other changes
    (60, {}),
    (120, {}),
    (120, {"channels": 8}),
    (120, {"channels": 32}),
    (120, {"depth": 8}),
    (120, {"batch_size": 5}),
    (240, {}),
]


def peak_bytes(height: int, changes: dict[str, int], out: Path) -> tuple[float, float]:
    """``(peak resident bytes, seconds)`` of one two-step training in a child process."""
    objects = ROOT / "demos" / "objects"
    cmd = [sys.executable, "-m", "lfd_nemo.cli", "-q", "train"]
    cmd += ["--positive", str(objects / "cow.mp4"), "--negative", str(objects / "cube.mp4")]
    cmd += ["-o", str(out / "det.pt"), "--height", str(height), "--steps", "2"]
    cmd += ["--restarts", "1", "--set", "redraws=0", "--set", "val_every=1"]
    cmd += ["--set", "min_object_width=0"]
    for key, value in changes.items():
        cmd += ["--set", f"{key}={value}"]
    t0 = time.perf_counter()
    child = subprocess.Popen(cmd)
    _, status, usage = os.wait4(child.pid, 0)  # this child's own peak (ru_maxrss, KiB)
    child.returncode = os.waitstatus_to_exitcode(status)
    if child.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} exited with {child.returncode}")
    return usage.ru_maxrss * 1024, time.perf_counter() - t0


def main() -> None:
    print(f"# {cpu_name()}, {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}")
    with tempfile.TemporaryDirectory() as tmp:
        for height, changes in RUNS:
            peak, seconds = peak_bytes(height, changes, Path(tmp))
            size = (height, height * 4 // 3)  # the cow's 4:3 frames
            est = TrainConfig(**changes).training_bytes(size)
            row = {"input": f"{size[0]}x{size[1]}", **changes}
            row |= {"peak_gb": round(peak / 1e9, 2), "estimate_gb": round(est / 1e9, 2)}
            print(json.dumps(row | {"seconds": round(seconds, 1)}), flush=True)


if __name__ == "__main__":
    main()
