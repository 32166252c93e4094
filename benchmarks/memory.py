"""Peak memory of `lfd-nemo reward`, `detect` and `extract` on 1280x720 videos of 1 and 10 minutes.

    .venv/bin/python -m benchmarks.memory                       # 1 and 10 minutes, 30 fps
    .venv/bin/python -m benchmarks.memory --minutes 0.5 2 --json out/bench/memory.json

Issue 18: the reward and the demo ends decoded whole videos at full size (600 frames of
720p: 3.5 GB). Now they stream, so peak memory should not grow with the video's length.
The videos are synthetic (a red square crossing a grey 1280x720 frame, mp4v) and are
written under ``--work`` (default: a temporary folder; they are not kept). One tiny detector
is trained first from short 720p object videos (not measured). Each command then runs as
the real CLI in a fresh process, and its peak resident memory is the kernel's ``ru_maxrss``
of that process (``os.wait4``): what a user's machine must have. `extract` runs with the
detector already cached, with the long video as its demonstration. This script prints
figures; it asserts nothing.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

W, H, FPS = 1280, 720, 30.0
TINY = {
    "height": 60,
    "depth": 2,
    "channels": 8,
    "steps": 20,
    "restarts": 1,
    "val_batches": 2,
    "val_every": 10,
    "d_min": 10,
    "d_max": 20,
}


def write_video(path: Path, n: int, square: bool, seed: int = 0) -> Path:
    """A 1280x720 mp4: grey with a little texture, a red square crossing it (or not)."""
    rng = np.random.default_rng(seed)
    coarse = rng.integers(90, 160, (H // 40, W // 40, 3)).astype(np.uint8)
    bg = cv2.resize(coarse, (W, H), interpolation=cv2.INTER_LINEAR)
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), FPS, (W, H))
    for i in range(n):
        frame = bg.copy()
        if square:
            t = i / max(1, n - 1)
            x = int(80 + (W - 240) * t + 60 * np.sin(i / 9.0))
            y = int(H / 2 + (H / 3) * np.sin(i / 23.0))
            frame[y - 30 : y + 30, x - 30 : x + 30] = (40, 40, 220)  # BGR red
        writer.write(frame)
    writer.release()
    return path


def peak_rss(cmd: list[str]) -> tuple[float, float, int]:
    """Run `cmd`; return (peak resident memory in MiB, wall seconds, exit code)."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(
        cmd,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        env={**os.environ, "OMP_NUM_THREADS": "1"},
    )
    _, status, usage = os.wait4(proc.pid, 0)
    err = proc.stderr.read().decode(errors="replace") if proc.stderr else ""
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode not in (0, 2):  # 2: e.g. an object never detected; still measured
        sys.stderr.write(err)
        raise SystemExit(f"{' '.join(cmd)} failed with exit code {proc.returncode}")
    return usage.ru_maxrss / 1024.0, time.perf_counter() - t0, proc.returncode  # KiB -> MiB


def cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "lfd_nemo.cli", "-q", *args]


def task_file(root: Path, demo: Path, name: str) -> Path:
    objects = root / "objects"
    task = {
        "name": name,
        "objects": {"red": str(objects / "red.mp4")},
        "negatives": [str(objects / "background.mp4")],
        "demonstrations": [str(demo)],
        "detector": TINY,
    }
    p = root / f"{name}.yaml"
    p.write_text(json.dumps(task))
    return p


def reward_spec(out: Path) -> Path:
    """A reward.json with one term for the detector extract wrote (so `reward` runs it)."""
    from lfd_nemo.spec import FrameSize, RewardSpec, RewardTerm

    meta = json.loads((out / "detectors" / "red.json").read_text())
    p = out / "reward_bench.json"
    RewardSpec(
        task="memory",
        frame_size=FrameSize(W, H),
        detectors={"red": "detectors/red.pt"},
        terms=[RewardTerm("red", (W / 2, H / 2), ((400.0, 0.0), (0.0, 400.0)))],
        min_std_px=2.0,
        detector_fingerprints={"red": meta["fingerprint"]},
    ).save(p)
    return p


def measure(minutes: list[float], work: Path) -> dict:
    objects = work / "objects"
    objects.mkdir(parents=True, exist_ok=True)
    write_video(objects / "red.mp4", 150, square=True, seed=1)
    write_video(objects / "background.mp4", 150, square=False, seed=1)
    cache = work / "cache"
    figures: dict[str, object] = {
        "machine": platform.platform(),
        "python": platform.python_version(),
        "video": f"{W}x{H} mp4v at {FPS:g} fps, synthetic",
        "runs": [],
    }
    first = True
    for m in minutes:
        n = round(m * 60 * FPS)
        t0 = time.perf_counter()
        video = work / f"demo_{m:g}min.mp4"
        if not video.exists():  # kept in --work between runs: the same video
            write_video(video, n, square=True)
            print(f"{m:g} min: wrote {n} frames in {time.perf_counter() - t0:.0f} s", flush=True)
        task = task_file(work, video, f"memory_{str(m).replace('.', '_')}min")
        out = work / f"out_{m:g}"
        if first:  # train the detector once; not measured
            peak_rss(
                cli("extract", str(task), "--out", str(work / "prime"), "--cache-dir", str(cache))
            )
            first = False
        row: dict[str, object] = {"minutes": m, "frames": n}
        mib, s, rc = peak_rss(
            cli("extract", str(task), "--out", str(out), "--cache-dir", str(cache))
        )
        row["extract"] = {"peak_mib": round(mib, 1), "seconds": round(s, 1), "rc": rc}
        det = out / "detectors" / "red.pt"
        mib, s, rc = peak_rss(cli("detect", str(det), str(video), "-o", str(work / "d.csv")))
        row["detect"] = {"peak_mib": round(mib, 1), "seconds": round(s, 1), "rc": rc}
        spec = reward_spec(out)
        mib, s, rc = peak_rss(cli("reward", str(spec), str(video), "-o", str(work / "r.csv")))
        row["reward"] = {"peak_mib": round(mib, 1), "seconds": round(s, 1), "rc": rc}
        rows = len((work / "r.csv").read_text().splitlines()) - 1
        assert rows == n, f"reward wrote {rows} rows for {n} frames"
        print(
            f"{m:g} min ({n} frames): peak MiB extract {row['extract']['peak_mib']}, "
            f"detect {row['detect']['peak_mib']}, reward {row['reward']['peak_mib']}",
            flush=True,
        )
        figures["runs"].append(row)
    runs = figures["runs"]
    if len(runs) >= 2:
        lo, hi = runs[0], runs[-1]
        figures["growth"] = {
            cmd: round(hi[cmd]["peak_mib"] / lo[cmd]["peak_mib"] - 1.0, 4)
            for cmd in ("extract", "detect", "reward")
        }
    return figures


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, nargs="+", default=[1.0, 10.0])
    parser.add_argument("--work", type=Path, help="folder for the videos (default: a temp dir)")
    parser.add_argument("--json", type=Path, help="also write the figures here")
    args = parser.parse_args(argv)
    work = args.work or Path(tempfile.mkdtemp(prefix="lfd-nemo-memory-"))
    try:
        figures = measure(args.minutes, work)
    finally:
        if args.work is None:
            shutil.rmtree(work, ignore_errors=True)
    figures["date"] = time.strftime("%Y-%m-%d %H:%M")
    print(json.dumps(figures, indent=1))
    if "growth" in figures:
        growth = ", ".join(f"{k} {v:+.1%}" for k, v in figures["growth"].items())
        print(f"peak memory from {args.minutes[0]:g} to {args.minutes[-1]:g} min: {growth}")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(figures, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
