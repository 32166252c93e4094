"""`lfd-nemo label` on a 20-episode 1280x720 LeRobot dataset: frames/s, peak memory, Ctrl-C.

    OMP_NUM_THREADS=1 python -m benchmarks.label_speed --reward out/cow_top/reward.json

Issue 16's "done when": the sidecar's rewards equal `RewardFunction.rewards` on the same
frames; Ctrl-C and a rerun finish without redoing finished episodes; peak memory stays under
1.5 GB for a dataset larger than that decoded. The dataset is LeRobot v3.0 with AV1 video
(`benchmarks.lerobot_fixtures`, LeRobot's encoder defaults): the 8 cow_top demo renders,
upscaled from 320x240 to 1280x720 (INTER_LINEAR) and cycled into 20 episodes. Every command
is the real CLI in a fresh process; its peak resident memory is the kernel's ``ru_maxrss``
(``os.wait4``). The baseline in the same run: decoding alone (PyAV, the same frames) and the
torch reward alone on frames already decoded (``RewardFunction.evaluate``, batches of 32).
Figures are printed; nothing is asserted.

``--backends`` instead compares `label`'s two backends on the same dataset: the reward's
ONNX graph is exported next to the spec (``lfd-nemo export``, where ``--backend onnx`` looks
for it), then ``label --backend torch`` and ``--backend onnx`` run in turn, twice each (so a
load that changes during the run hits both alike), and the two sidecars are compared.
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from benchmarks import lerobot_fixtures as lf

ROOT = Path(__file__).resolve().parents[1]
CAMERA = "observation.images.top"
W, H = 1280, 720


def upscaled(path: Path):
    for f in lf.mp4_frames(path):
        yield cv2.resize(f, (W, H), interpolation=cv2.INTER_LINEAR)


def _default_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def run(cmd: list[str], interrupt_when=None) -> tuple[float, float, int, str, float | None]:
    """(peak RSS MiB, seconds, exit code, stderr, when SIGINT was sent s) of a command;
    SIGINT once `interrupt_when()` is true."""
    t0 = time.perf_counter()
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(ROOT)}
    with tempfile.TemporaryFile() as err_file:  # a file, not a pipe: a full pipe would block
        # SIGINT back to its default in the child: a shell starts background jobs with it
        # ignored, and Python then installs no KeyboardInterrupt handler
        proc = subprocess.Popen(cmd, env=env, stderr=err_file, preexec_fn=_default_sigint)
        sent = None
        pid, status, usage = 0, 0, None
        while interrupt_when is not None and sent is None:
            pid, status, usage = os.wait4(proc.pid, os.WNOHANG)  # pid 0: still running
            if pid:
                break
            if interrupt_when():
                sent = time.perf_counter() - t0
                proc.send_signal(signal.SIGINT)
            time.sleep(0.1)
        if not pid:
            _, status, usage = os.wait4(proc.pid, 0)
        proc.returncode = os.waitstatus_to_exitcode(status)
        err_file.seek(0)
        err = err_file.read().decode(errors="replace")
    secs = time.perf_counter() - t0
    return usage.ru_maxrss / 1024.0, secs, proc.returncode, err, sent


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reward", type=Path, required=True, help="a cow_top reward.json")
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--work", type=Path, default=None)
    ap.add_argument("--backends", action="store_true", help="torch vs onnx label (see above)")
    args = ap.parse_args()
    work = args.work or Path(tempfile.mkdtemp(prefix="label-bench-"))
    demos = sorted((ROOT / "demos" / "cow_top").glob("*.mp4"))
    root = work / "dataset"
    if not (root / "meta" / "info.json").is_file():
        shutil.rmtree(root, ignore_errors=True)
        t0 = time.perf_counter()
        eps = [upscaled(demos[i % len(demos)]) for i in range(args.episodes)]
        lf.write_v30(root, eps, CAMERA)
        print(f"wrote {root} in {time.perf_counter() - t0:.0f} s")

    import pyarrow.parquet as pq
    import torch

    from lfd_nemo.lerobot import LeRobotDataset, iter_episode
    from lfd_nemo.reward import RewardFunction

    torch.set_num_threads(1)
    ds = LeRobotDataset.open(root)
    episodes = ds.episodes(CAMERA)
    frames = sum(e.length for e in episodes)
    decoded_gb = frames * W * H * 3 / 1e9
    video_mb = sum(p.stat().st_size for p in (root / "videos").rglob("*.mp4")) / 1e6
    print(
        f"dataset: {len(episodes)} episodes, {frames} frames of {W}x{H}, AV1 {video_mb:.0f} MB, "
        f"{decoded_gb:.2f} GB decoded"
    )

    if args.backends:
        compare_backends(args.reward, root, work, frames)
        return
    t0 = time.perf_counter()
    for ep in episodes:
        for _ in iter_episode(ep, ds.fps):
            pass
    decode_s = time.perf_counter() - t0
    rf = RewardFunction.from_spec(args.reward)
    chunks = list(iter_episode(episodes[0], ds.fps))
    n0 = sum(len(c) for c in chunks)
    t0 = time.perf_counter()
    for c in chunks:
        rf.evaluate(c)
    reward_fps = n0 / (time.perf_counter() - t0)
    print(f"decode only (PyAV, AV1 720p): {frames / decode_s:.1f} frames/s")
    print(f"torch reward only (decoded frames, batches of 32): {reward_fps:.1f} frames/s")

    out = work / "rewards.parquet"
    out.unlink(missing_ok=True)
    cli = [
        sys.executable,
        "-m",
        "lfd_nemo.cli",
        "-q",
        "label",
        str(args.reward),
        str(root),
        "--camera",
        CAMERA,
        "-o",
        str(out),
    ]
    rss, secs, rc, err, _ = run(cli)
    print(
        f"label, one run: exit {rc}, {secs:.1f} s, {frames / secs:.1f} frames/s "
        f"(process start and model load included), peak RSS {rss:.0f} MiB"
    )
    if rc != 0:
        sys.stderr.write(err)
        raise SystemExit(rc)
    full = pq.read_table(out)

    # the same frames through RewardFunction directly (two episodes, the same batches)
    idx = np.asarray(full.column("episode_index"))
    worst = 0.0
    for ep in (episodes[0], episodes[-1]):
        r = np.concatenate([rf.rewards(c) for c in iter_episode(ep, ds.fps)])
        worst = max(
            worst, float(np.abs(np.asarray(full.column("reward"))[idx == ep.index] - r).max())
        )
    print(
        f"sidecar vs RewardFunction.rewards on the same frames (episodes 0 and "
        f"{episodes[-1].index}): max |diff| {worst:.3g}"
    )

    # Ctrl-C half way, then the same command again
    out2 = work / "rewards_interrupted.parquet"
    out2.unlink(missing_ok=True)
    shutil.rmtree(work / f".{out2.name}.parts", ignore_errors=True)
    parts = work / f".{out2.name}.parts"

    def half_done() -> bool:
        return len(list(parts.rglob("*.parquet"))) >= len(episodes) // 2

    rss1, s1, rc1, _, sent = run(cli[:-1] + [str(out2)], interrupt_when=half_done)
    kept = len(list(parts.rglob("*.parquet")))
    rerun = [c for c in cli[:-1] if c != "-q"] + [str(out2)]  # not quiet: its log says what it kept
    rss2, s2, rc2, err2, _ = run(rerun)
    said = [line for line in err2.replace("\r", "\n").splitlines() if "wrote the reward" in line]
    same = pq.read_table(out2).equals(full)
    print(
        f"Ctrl-C sent at {sent if sent is not None else float('nan'):.1f} s, ended at "
        f"{s1:.1f} s: exit {rc1}, {kept} episodes kept, peak RSS {rss1:.0f} MiB; "
        f"rerun: exit {rc2}, {s2:.1f} s, peak RSS {rss2:.0f} MiB; "
        f"sidecar identical to the one-run sidecar: {same}"
    )
    print(f"rerun's log: {said[-1] if said else '(no log line)'}")


def compare_backends(reward: Path, root: Path, work: Path, frames: int) -> None:
    """`label` with ``--backend torch`` and ``--backend onnx`` in turn (module docstring)."""
    import pyarrow.parquet as pq

    graph = reward.with_suffix(".onnx")
    cli = [sys.executable, "-m", "lfd_nemo.cli", "-q"]
    rss, secs, rc, err, _ = run([*cli, "export", str(reward), "-o", str(graph)])
    if rc != 0:
        sys.stderr.write(err)
        raise SystemExit(rc)
    print(f"exported {graph} in {secs:.1f} s")
    rows: dict[str, list[tuple[float, float]]] = {"torch": [], "onnx": []}
    for _ in range(2):
        for backend in rows:
            out = work / f"rewards_{backend}.parquet"
            out.unlink(missing_ok=True)
            cmd = [*cli, "label", str(reward), str(root), "--camera", CAMERA, "-o", str(out)]
            rss, secs, rc, err, _ = run([*cmd, "--backend", backend])
            if rc != 0:
                sys.stderr.write(err)
                raise SystemExit(rc)
            rows[backend].append((frames / secs, rss))
            fps = frames / secs
            print(f"label --backend {backend}: {fps:.1f} frames/s, peak RSS {rss:.0f} MiB")
    mean = {k: sum(f for f, _ in v) / len(v) for k, v in rows.items()}
    t, o = (pq.read_table(work / f"rewards_{k}.parquet") for k in ("torch", "onnx"))
    diff = np.abs(np.asarray(t.column("reward")) - np.asarray(o.column("reward"))).max()
    agree = (np.asarray(t.column("success")) == np.asarray(o.column("success"))).mean()
    print(
        f"mean frames/s: torch {mean['torch']:.1f}, onnx {mean['onnx']:.1f} "
        f"(onnx / torch {mean['onnx'] / mean['torch']:.2f}); sidecars: max |reward diff| "
        f"{diff:.2g}, success agrees on {100 * agree:.1f} % of frames"
    )


if __name__ == "__main__":
    main()
