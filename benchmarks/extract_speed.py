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


def measure(task: Path, cache: Path, out: Path, warm_runs: int = 3, cold: bool = True) -> dict:
    """Time a cold extract (``cache`` must hold none of the task's detectors) and warm ones.

    Args:
        task: the task YAML.
        cache: detector cache of the runs; the cold run fills it.
        out: folder for the runs' outputs (one subfolder per run).
        warm_runs: how many warm runs (the median is the figure).
        cold: False: warm runs only, on a cache that has the detectors.

    Returns:
        ``{"task", "cold_s" (if cold), "train_s": [per detector, from their metadata],
        "warm_s": [...], "warm_median_s"}``.
    """
    figures: dict[str, object] = {"task": str(task)}
    if cold:
        figures["cold_s"] = round(_run(task, out / "cold", cache), 2)
        figures["train_s"] = {}
        for meta in sorted((cache / "detectors").glob("*.json")):
            info = json.loads(meta.read_text())
            figures["train_s"][info.get("name", meta.stem)] = info.get("seconds")
    warm = [_run(task, out / f"warm{i}", cache) for i in range(warm_runs)]
    figures["warm_s"] = [round(w, 2) for w in warm]
    figures["warm_median_s"] = round(sorted(warm)[len(warm) // 2], 2) if warm else None
    return figures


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
        cold = not args.warm_only
        if cold and args.cache_dir is not None and any((cache / "detectors").glob("*.pt")):
            raise SystemExit("the cold run needs an empty cache: drop --cache-dir")
        figures = measure(args.task, cache, tmp_path, args.warm_runs, cold=cold)
        figures["machine"] = f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPUs"
        figures["python"] = platform.python_version()
        if "cold_s" in figures:
            print(f"cold extract (trains every detector): {figures['cold_s']:7.1f} s")
        warm = figures["warm_s"]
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
