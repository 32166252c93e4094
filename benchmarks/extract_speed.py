"""Wall time of `lfd-nemo extract`: a cold run (empty detector cache) and a warm run.

    .venv/bin/python -m benchmarks.extract_speed                 # tasks/cow_top.yaml
    .venv/bin/python -m benchmarks.extract_speed tasks/all_top_left.yaml --warm-only
    .venv/bin/python -m benchmarks.extract_speed --json out/bench/extract_speed.json

Targets (issue 4): cold ``cow_top`` under 5 minutes on the 2-core development machine, warm
(nothing to train) under 15 s. Each run is the real CLI in a fresh process (``python -m
lfd_nemo.cli extract``), so the warm figure includes interpreter start-up, imports, video
decoding and writing every output: what a user waits for. The cold run uses a new empty
cache folder; the warm runs reuse it. This script prints figures; it asserts nothing.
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


def _run(task: Path, out: Path, cache: Path, retrain: bool = False) -> float:
    cmd = [
        sys.executable,
        "-m",
        "lfd_nemo.cli",
        "-q",
        "extract",
        str(task),
        "--out",
        str(out),
        "--cache-dir",
        str(cache),
    ]
    if retrain:
        cmd.append("--retrain")
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    seconds = time.perf_counter() - t0
    if proc.returncode != 0:
        sys.stderr.write(proc.stderr)
        raise SystemExit(f"extract failed with exit code {proc.returncode}")
    return seconds


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("task", nargs="?", type=Path, default=Path("tasks/cow_top.yaml"))
    parser.add_argument(
        "--cache-dir", type=Path, help="cache for the warm runs (default: the cold run's new cache)"
    )
    parser.add_argument(
        "--warm-only",
        action="store_true",
        help="skip the cold run (needs a --cache-dir that has the detectors)",
    )
    parser.add_argument("--warm-runs", type=int, default=3, help="warm repetitions (default 3)")
    parser.add_argument("--json", type=Path, help="also write the figures to this JSON file")
    args = parser.parse_args(argv)

    with tempfile.TemporaryDirectory(prefix="lfd-nemo-bench-") as tmp:
        tmp_path = Path(tmp)
        cache = args.cache_dir or tmp_path / "cache"
        figures: dict[str, object] = {
            "task": str(args.task),
            "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPUs",
            "python": platform.python_version(),
        }
        if not args.warm_only:
            if args.cache_dir is not None and any((cache / "detectors").glob("*.pt")):
                raise SystemExit("the cold run needs an empty cache: drop --cache-dir")
            cold = _run(args.task, tmp_path / "cold", cache)
            figures["cold_s"] = round(cold, 2)
            print(f"cold extract (trains every detector): {cold:7.1f} s")
        warm = [_run(args.task, tmp_path / f"warm{i}", cache) for i in range(args.warm_runs)]
        figures["warm_s"] = [round(w, 2) for w in warm]
        figures["warm_median_s"] = round(sorted(warm)[len(warm) // 2], 2)
        print(
            f"warm extract (nothing to train):      {figures['warm_median_s']:7.1f} s "
            f"(median of {len(warm)}: {', '.join(f'{w:.1f}' for w in warm)})"
        )
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(figures, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
