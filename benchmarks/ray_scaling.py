"""Wall time of a 5-object `lfd-nemo extract` with `--ray` against without, and a projection.

    .venv/bin/python -m benchmarks.ray_scaling                       # reduced steps (default)
    .venv/bin/python -m benchmarks.ray_scaling --steps 120 --restarts 3 --redraws 2  # default
    .venv/bin/python -m benchmarks.ray_scaling --json benchmarks/results/ray/ray_scaling.json

In one run, on a cold cache each (a fresh temporary cache folder): `extract
tasks/all_top_left.yaml` in a fresh process without Ray (torch's default threads), then the
same with ``--ray --ray-cpus 1`` (a local Ray instance, one job per detector, one CPU and one
torch thread each). A default-config detector takes minutes on the 2-core development
machine, so by default the task's ``detector:`` block is overridden with fewer steps and no
restarts or redraws (printed, and recorded in the JSON); the per-detector seconds are those
the detectors record in their metadata.

Then Ray's overhead, measured in this process on a fresh local instance: ``ray.init``, the
first call on a new worker (process start and imports), a no-op task's round trip (median
of 50), and shipping the task's videos through the object store (``ray.put`` of the bytes
+ a task that fetches them and writes them to a temporary folder). The projection for N
objects on M machines of k cores (one job per core) is
``start + ceil(N / (M k)) * (detector + per-job overhead) + the rest of the extract``,
from those figures. This script prints figures; it asserts nothing.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

TASK = Path("tasks/all_top_left.yaml")
PROJECT_N = 50
PROJECT_M = (1, 4, 16)
PROJECT_K = (2, 16)


def reduced_task(task: Path, folder: Path, overrides: dict) -> Path:
    """A copy of `task` with absolute video paths and its `detector:` block overridden."""
    data = yaml.safe_load(task.read_text())
    base = task.resolve().parent

    def absolute(p: str) -> str:
        return str((base / p).resolve()) if not Path(p).is_absolute() else p

    data["objects"] = {k: absolute(v) for k, v in data["objects"].items()}
    data["negatives"] = [absolute(v) for v in data.get("negatives", [])]
    data["demonstrations"] = [absolute(v) for v in data["demonstrations"]]
    data["detector"] = {**data.get("detector", {}), **overrides}
    out = folder / task.name
    out.write_text(yaml.safe_dump(data))
    return out


def timed_extract(task: Path, out: Path, cache: Path, ray: bool) -> float:
    cmd = [sys.executable, "-m", "lfd_nemo.cli", "-q", "extract", str(task)]
    cmd += ["--out", str(out), "--cache-dir", str(cache)]
    if ray:
        cmd += ["--ray", "--ray-cpus", "1"]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    seconds = time.perf_counter() - t0
    if proc.returncode not in (0, 2) or not (out / "reward.json").is_file():
        sys.stderr.write(proc.stderr)
        raise SystemExit(f"extract failed with exit code {proc.returncode}")
    return seconds


def detector_seconds(cache: Path) -> dict[str, float]:
    """Training seconds each cached detector records (`train_detector`'s own clock)."""
    out = {}
    for meta in sorted((cache / "detectors").glob("*.json")):
        info = json.loads(meta.read_text())
        out[info.get("name", meta.stem)] = round(float(info["seconds"]), 2)
    return out


def _noop() -> int:
    return os.getpid()


def _imports() -> float:
    t0 = time.perf_counter()
    import lfd_nemo.train  # noqa: F401 - what a detector job imports first

    return time.perf_counter() - t0


def _fetch(refs: list) -> float:
    """Inside a worker: fetch the videos' bytes and write them to a temporary folder."""
    import ray

    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        for k, ref in enumerate(ray.get(refs)):
            for name, data in ref.items():
                (Path(tmp) / f"{k}_{name}").write_bytes(data)
    return time.perf_counter() - t0


def ray_overhead(videos: list[Path]) -> dict[str, float]:
    """Ray's own costs on a fresh local instance (see the module docstring)."""
    import ray

    t0 = time.perf_counter()
    ray.init(num_cpus=2, include_dashboard=False, logging_level="WARNING")
    figures = {"init_s": time.perf_counter() - t0}
    try:
        noop, imports, fetch = (
            ray.remote(f).options(num_cpus=1) for f in (_noop, _imports, _fetch)
        )
        t0 = time.perf_counter()
        in_worker = ray.get(imports.remote())
        figures["first_job_on_new_worker_s"] = time.perf_counter() - t0
        figures["worker_imports_s"] = in_worker
        ray.get(noop.remote())
        trips = []
        for _ in range(50):
            t0 = time.perf_counter()
            ray.get(noop.remote())
            trips.append(time.perf_counter() - t0)
        figures["noop_round_trip_ms"] = 1000 * statistics.median(trips)
        t0 = time.perf_counter()
        refs = [ray.put({p.name: p.read_bytes()}) for p in videos]
        figures["put_videos_s"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        figures["worker_fetch_write_s"] = ray.get(fetch.remote(refs))
        figures["fetch_round_trip_s"] = time.perf_counter() - t0
        figures["video_mb"] = sum(p.stat().st_size for p in videos) / 1e6
    finally:
        ray.shutdown()
    return {k: round(v, 4) for k, v in figures.items()}


def projection(detector_s: float, per_job_s: float, start_s: float, rest_s: float) -> list:
    """Wall time of N objects on M machines of k cores, one single-core job per core."""
    rows = []
    for k in PROJECT_K:
        for m in PROJECT_M:
            waves = math.ceil(PROJECT_N / (m * k))
            total = start_s + waves * (detector_s + per_job_s) + rest_s
            rows.append({"N": PROJECT_N, "M": m, "k": k, "waves": waves, "wall_s": round(total)})
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("task", nargs="?", type=Path, default=TASK)
    parser.add_argument("--steps", type=int, default=20, help="detector steps (default 20)")
    parser.add_argument("--restarts", type=int, default=1, help="restarts (default 1: none)")
    parser.add_argument("--redraws", type=int, default=0, help="redraws (default 0)")
    parser.add_argument(
        "--ray-first",
        action="store_true",
        help="run the --ray extract first (on a shared machine: brackets a change of load)",
    )
    parser.add_argument("--json", type=Path, help="also write the figures to this JSON file")
    args = parser.parse_args(argv)
    overrides = {"steps": args.steps, "restarts": args.restarts, "redraws": args.redraws}
    os.environ.setdefault("OMP_NUM_THREADS", str(os.cpu_count() or 1))

    with tempfile.TemporaryDirectory(prefix="lfd-nemo-ray-bench-") as tmp:
        tmp_path = Path(tmp)
        task = reduced_task(args.task, tmp_path, overrides)
        print(f"task {args.task} with detector overrides {overrides} (cold cache each run)")
        runs = {}
        order = [("local", False), ("ray", True)]
        for name, ray in reversed(order) if args.ray_first else order:
            cache = tmp_path / f"cache_{name}"
            wall = timed_extract(task, tmp_path / f"out_{name}", cache, ray)
            runs[name] = {"wall_s": round(wall, 2), "detector_s": detector_seconds(cache)}
            per = runs[name]["detector_s"].values()
            print(
                f"extract {'--ray --ray-cpus 1' if ray else 'without Ray':18s}: {wall:7.1f} s "
                f"(detectors {min(per):.1f}-{max(per):.1f} s each)"
            )
        data = yaml.safe_load(task.read_text())
        videos = sorted({Path(v) for v in [*data["objects"].values(), *data["negatives"]]})
        overhead = ray_overhead(videos)

    ratio = runs["ray"]["wall_s"] / runs["local"]["wall_s"]
    print(f"ratio --ray / without: {ratio:.2f}")
    for key, value in overhead.items():
        print(f"  ray {key}: {value}")
    # On a cluster without shared storage (--ray-videos store): the driver puts every video
    # once (start-up), each job fetches its videos (the object's and its negatives: here
    # every video of the task) and writes them to a temporary folder, plus a round trip.
    per_job = overhead["noop_round_trip_ms"] / 1000 + overhead["worker_fetch_write_s"]
    detector_1core = statistics.median(runs["ray"]["detector_s"].values())
    sum_local = sum(runs["local"]["detector_s"].values())
    rest = max(0.0, runs["local"]["wall_s"] - sum_local)  # start-up, demos, outputs
    start = overhead["init_s"] + overhead["first_job_on_new_worker_s"] + overhead["put_videos_s"]
    rows = projection(detector_1core, per_job, start, rest)
    print(
        f"projection (detector {detector_1core:.1f} s on one core, per-job overhead "
        f"{per_job:.3f} s, Ray start {start:.1f} s, rest of extract {rest:.1f} s):"
    )
    for r in rows:
        print(
            f"  N={r['N']} on M={r['M']:2d} x k={r['k']:2d} cores: {r['waves']:2d} waves, "
            f"{r['wall_s']:6d} s"
        )
    figures = {
        "task": str(args.task),
        "detector_overrides": overrides,
        "order": "ray first" if args.ray_first else "local first",
        "runs": runs,
        "ratio_ray_over_local": round(ratio, 3),
        "ray_overhead": overhead,
        "per_job_overhead_s": round(per_job, 4),
        "projection": rows,
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPUs",
        "load_average": [round(x, 2) for x in os.getloadavg()],
        "python": platform.python_version(),
        "ray": __import__("ray").__version__,
    }
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(figures, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
