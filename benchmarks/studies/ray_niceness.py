"""Why a local Ray instance started by lfd-nemo runs its workers at nice 0 (2026-12-18).

    .venv/bin/python -m benchmarks.studies.ray_niceness \\
        --json benchmarks/studies/ray_niceness/record.json

Ray runs its worker processes at nice 15 (its ``worker_niceness``), so that its own
processes stay responsive. A detector job of ``--ray-cpus 2`` runs two OpenMP threads; when
another process keeps one of the machine's cores busy, the thread on that core gets little
of it at nice 15, and the other waits for it at every barrier. This script measures that:
``lfd-nemo extract --ray`` of a reduced ``cow_top`` (two objects, `OVERRIDES`, a cold
cache each run) on a local Ray instance of 2 CPUs started with ``worker_niceness`` 15 and 0,
each on an idle machine and with one busy-looping process (nice 0) beside it, for
``--ray-cpus`` 2 and 1. It prints each run's wall time and the detectors' own training
seconds (their metadata); it asserts nothing. The record chose `lfd_nemo.ray_backend.
LOCAL_SYSTEM_CONFIG`.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

from benchmarks.ray_scaling import detector_seconds, reduced_task

ROOT = Path(__file__).resolve().parents[2]
TASK = ROOT / "tasks" / "cow_top.yaml"
OBJECTS = ("cow", "cube")
OVERRIDES = {"steps": 20, "restarts": 1, "redraws": 0}
BURN = "while True: pass"

# one extract in a fresh process on a Ray instance it starts itself with the given niceness
EXTRACT = """
import sys, ray
from lfd_nemo.cli import main
ray.init(num_cpus=2, include_dashboard=False, logging_level="WARNING",
         _system_config={{"worker_niceness": {niceness}}})
sys.exit(main(["-q", "extract", {task!r}, "--out", {out!r}, "--cache-dir", {cache!r},
               "--ray", "--ray-cpus", "{cpus}"]))
"""


def two_object_task(folder: Path) -> Path:
    """`TASK` with only `OBJECTS` (their negatives: each other and the hand) and `OVERRIDES`."""
    path = reduced_task(TASK, folder, OVERRIDES)
    data = yaml.safe_load(path.read_text())
    data["objects"] = {k: v for k, v in data["objects"].items() if k in OBJECTS}
    path.write_text(yaml.safe_dump(data))
    return path


def timed_run(task: Path, folder: Path, niceness: int, cpus: int, busy: bool) -> dict:
    """One extract (`EXTRACT`), beside a busy loop when ``busy``: wall and detector seconds."""
    out, cache = folder / "out", folder / "cache"
    code = EXTRACT.format(
        niceness=niceness, task=str(task), out=str(out), cache=str(cache), cpus=cpus
    )
    burner = subprocess.Popen([sys.executable, "-c", BURN]) if busy else None
    try:
        t0 = time.perf_counter()
        proc = subprocess.run(
            [sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT
        )
        wall = time.perf_counter() - t0
    finally:
        if burner is not None:
            burner.kill()
            burner.wait()
    if proc.returncode not in (0, 2) or not (out / "reward.json").is_file():
        sys.stderr.write(proc.stderr)
        raise SystemExit(f"extract failed with exit code {proc.returncode}")
    return {"wall_s": round(wall, 1), "detector_s": detector_seconds(cache)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", type=Path, help="also write the figures to this JSON file")
    args = parser.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory(prefix="lfd-nemo-niceness-") as tmp:
        task = two_object_task(Path(tmp))
        print(f"cow_top with objects {OBJECTS} and detector overrides {OVERRIDES}")
        for cpus in (2, 1):
            for niceness in (15, 0):
                for busy in (False, True):
                    folder = Path(tmp) / f"c{cpus}_n{niceness}_{'busy' if busy else 'idle'}"
                    row = {"cpus": cpus, "niceness": niceness, "busy": busy}
                    row.update(timed_run(task, folder, niceness, cpus, busy))
                    rows.append(row)
                    per = " ".join(f"{k} {v:.1f} s" for k, v in row["detector_s"].items())
                    print(
                        f"--ray-cpus {cpus}, worker nice {niceness:2d}, "
                        f"{'one core busy' if busy else 'idle        '}: "
                        f"wall {row['wall_s']:6.1f} s, detectors {per}",
                        flush=True,
                    )
    for cpus in (2, 1):
        for niceness in (15, 0):
            idle, busy = (
                r["wall_s"] for r in rows if r["cpus"] == cpus and r["niceness"] == niceness
            )
            print(f"--ray-cpus {cpus}, nice {niceness:2d}: busy / idle wall {busy / idle:.1f}x")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        record = {
            "date": time.strftime("%Y-%m-%d"),
            "machine": {
                "cpus": os.cpu_count(),
                "processor": platform.processor() or platform.machine(),
            },
            "task": f"{TASK.name} objects {list(OBJECTS)}",
            "overrides": OVERRIDES,
            "runs": rows,
        }
        args.json.write_text(json.dumps(record, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
