"""Where a detector's training seconds go on the fp32 machine, for the default schedule and
for the cheapest one the suite uses (one run of 120 steps, no restarts).

Issue 13 asks for <= 60 s per detector in a cold ``lfd-nemo extract tasks/cow_top.yaml``;
`benchmarks.studies.fp32_floor` showed the default's arithmetic alone takes 61 s here. This
study asks the next question: would a cheaper schedule get there? It trains the demo
world's cow (the object `fp32_floor` counted) with each schedule and times every phase of
`lfd_nemo.train.train_detector` by wrapping the functions that do them (so the seconds are
the phases' own, without a profiler's overhead):

- ``steps``: the optimiser steps (`_Run.step`), of which ``hard_negatives`` scores the
  candidate negatives (`_Run._hardest_negatives`);
- ``validation`` (`_Run.validate`), ``extent_fit`` (`fit_extent_head`), ``calibration``
  (`_calibrate_presence`), ``motion_check`` (`motion_agreement`), ``decode`` (`_load`:
  the positive and the negative videos), ``sizing`` (`choose_input_size`);
- ``other``: the rest (batch assembly outside the steps, the restarts' set-up).

The first optimiser of a process imports part of torch (about 2.5 s here); it is made
before the timing, as any process that trained before has paid it.

    OMP_NUM_THREADS=2 python -m benchmarks.studies.train_phases \\
        --out benchmarks/studies/train_phases/records.jsonl

Records: ``benchmarks/studies/train_phases/records.jsonl`` (docs/method.md, "Speed").
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import time
from collections import defaultdict
from collections.abc import Iterator
from pathlib import Path

import torch

from benchmarks.accuracy import demo_settings
from benchmarks.studies.fp32_floor import NAMES, cpu_name
from benchmarks.studies.restart_choice import emit_record
from lfd_nemo import train as train_module
from lfd_nemo.model import resolve_precision
from lfd_nemo.train_config import TrainConfig

#: schedule name -> TrainConfig overrides
SCHEDULES = {
    "default (3 restarts, rung 80, to 120: 280 steps)": {},
    "one run of 120 steps (the suite's budget)": {"restarts": 1},
}
#: phase -> (owner, attribute) of the function that does it
PHASES = {
    "steps": (train_module._Run, "step"),
    "hard_negatives": (train_module._Run, "_hardest_negatives"),
    "validation": (train_module._Run, "validate"),
    "extent_fit": (train_module, "fit_extent_head"),
    "calibration": (train_module, "_calibrate_presence"),
    "motion_check": (train_module, "motion_agreement"),
    "decode": (train_module, "_load"),
    "sizing": (train_module, "choose_input_size"),
}
INSIDE_STEPS = {"hard_negatives"}  # phases timed inside another one


@contextlib.contextmanager
def timed_phases() -> Iterator[dict[str, float]]:
    """Wrap every function of `PHASES` so that its seconds add up under its phase."""
    seconds: dict[str, float] = defaultdict(float)
    originals = []
    for phase, (owner, name) in PHASES.items():
        fn = getattr(owner, name)
        originals.append((owner, name, fn))

        @functools.wraps(fn)
        def wrapper(*args, _fn=fn, _phase=phase, **kwargs):
            t = time.perf_counter()
            try:
                return _fn(*args, **kwargs)
            finally:
                seconds[_phase] += time.perf_counter() - t

        setattr(owner, name, wrapper)
    try:
        yield seconds
    finally:
        for owner, name, fn in originals:
            setattr(owner, name, fn)


def measure(name: str, overrides: dict) -> dict:
    """Train `name` with the default config and `overrides`; the seconds of every phase."""
    positive, negatives = demo_settings()["tabletop"].training_videos(name, NAMES)
    with timed_phases() as seconds:
        t = time.perf_counter()
        det = train_module.train_detector(positive, negatives, TrainConfig(**overrides))
        total = time.perf_counter() - t
    phases = {k: round(seconds.get(k, 0.0), 2) for k in PHASES}
    accounted = sum(v for k, v in seconds.items() if k not in INSIDE_STEPS)
    phases["other"] = round(total - accounted, 2)
    steps = sum(r["steps"] for r in det.metadata["restarts"].values())
    return {
        "total_s": round(total, 1),
        "optimiser_steps": steps,
        "draws": len(det.metadata["draws"]),
        "s_per_step": round(seconds["steps"] / max(1, steps), 3),
        "phases_s": phases,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--object", default="cow", choices=NAMES)
    parser.add_argument("--out", type=Path, help="append the records here (JSON lines)")
    args = parser.parse_args()

    torch.optim.Adam([torch.zeros(1, requires_grad=True)])  # the one-time import (docstring)
    for schedule, overrides in SCHEDULES.items():
        record = {
            "schedule": schedule,
            "overrides": overrides,
            "object": args.object,
            "threads": torch.get_num_threads(),
            "precision": resolve_precision("auto"),
            "machine": cpu_name(),
            "torch": torch.__version__,
            "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
            **measure(args.object, overrides),
        }
        emit_record(record, args.out)


if __name__ == "__main__":
    main()
