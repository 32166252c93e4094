"""Frames/s of the exported reward (onnxruntime) against the torch reward, same frames.

    .venv/bin/lfd-nemo extract tasks/cow_top.yaml          # once: out/cow_top/reward.json
    .venv/bin/python -m benchmarks.onnx_speed [--spec out/cow_top/reward.json ...] \\
        [--frames 1024] [--threads 1 2] [--json OUT.json] [--docs docs/benchmarks.md]

Each reward spec is exported to a temporary ``reward.onnx`` (the export is timed too); then
for each thread count, ``RewardFunction.rewards`` on the tabletop test video's 320x240
frames in batches of 256 with the torch backend (``torch.set_num_threads``) and with the
onnx backend (onnxruntime's intra-op threads), taking turns batch by batch to ``--frames``
frames each after a warm-up (the median batch), in one process, so the ratios compare like
with like. It also prints how far the two backends' rewards are apart on those frames.
With ``--docs`` it rewrites the generated section ``onnx`` of that markdown file. Figures
to read, not assertions: other processes on the machine slow them down.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from lfd_nemo.reward import RewardFunction
from lfd_nemo.video import read_video

ROOT = Path(__file__).resolve().parents[1]
VIDEO = ROOT / "demos" / "test" / "rearrange.mp4"
SPEC = ROOT / "out" / "cow_top" / "reward.json"
BATCH = 256


def interleaved_fps(
    rfs: dict[str, RewardFunction], frames: np.ndarray, total: int
) -> dict[str, float]:
    """Median frames/s of each ``rf.rewards(frames)``, the backends taking turns.

    Each round times one call per backend in turn, so that a load that comes and goes on a
    shared machine slows both alike; the median over ``total / len(frames)`` rounds.
    """
    for rf in rfs.values():
        rf.rewards(frames[:16])  # warm-up: oneDNN primitives, onnxruntime's first run
    times: dict[str, list[float]] = {k: [] for k in rfs}
    for _ in range(max(1, total // len(frames))):
        for name, rf in rfs.items():
            t = time.perf_counter()
            rf.rewards(frames)
            times[name].append(len(frames) / (time.perf_counter() - t))
    return {k: float(np.median(v)) for k, v in times.items()}


def measure(spec: Path, total: int, threads: Sequence[int]) -> dict[str, Any]:
    """Export `spec`, then time both backends at each thread count."""
    from lfd_nemo.export import export_reward

    frames = read_video(VIDEO).frames[:BATCH]
    with tempfile.TemporaryDirectory() as tmp:
        graph = Path(tmp) / "reward.onnx"
        t = time.perf_counter()
        export_reward(spec, graph)
        export_s = time.perf_counter() - t
        size = graph.stat().st_size
        rows = []
        for n in threads:
            torch.set_num_threads(n)
            rf_torch = RewardFunction.from_spec(spec)
            rf_onnx = RewardFunction.from_spec(spec, backend="onnx", graph=graph, threads=n)
            fps = interleaved_fps({"torch": rf_torch, "onnx": rf_onnx}, frames, total)
            rows.append({"threads": n, "torch_fps": fps["torch"], "onnx_fps": fps["onnx"]})
        want, got = rf_torch.evaluate(frames), rf_onnx.evaluate(frames)
    det = next(iter(rf_torch.detectors.values()))
    return {
        "spec": str(spec),
        "objects": rf_torch.objects,
        "frames": f"{len(frames)} frames of {VIDEO.relative_to(ROOT)} (320x240), batches of "
        f"{BATCH}, the median of {max(1, total // BATCH)} batches per setting, the backends "
        f"taking turns",
        "network": f"{det.model.depth} blocks x {det.model.channels} ch @ "
        f"{det.input_size[0]}x{det.input_size[1]}, extent head {det.model.extent is not None}, "
        f"torch precision {det.precision}",
        "export_s": export_s,
        "graph_bytes": size,
        "rows": rows,
        "max_reward_diff": float(np.abs(got.reward - want.reward).max()),
        "success_agree": float((got.success == want.success).mean()),
        "machine": machine(),
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "load_5min": os.getloadavg()[1],
    }


def machine() -> str:
    import onnxruntime

    from benchmarks.run_all import _machine

    return f"{_machine()}, onnxruntime {onnxruntime.__version__}"


def markdown(results: list[dict[str, Any]]) -> str:
    r0 = results[0]
    lines = [
        "## The exported reward: onnxruntime vs torch",
        "",
        f"Measured by `python -m benchmarks.onnx_speed` on {r0['date']} ({r0['machine']}; "
        f"5-minute load average {r0['load_5min']:.1f} at the end): `RewardFunction.rewards` "
        f"on {r0['frames']}, the same frames for both backends in one process; network "
        f"{r0['network']}.",
        "",
        "| reward (objects) | threads | torch, frames/s | onnxruntime, frames/s | onnx / torch |",
        "|---|---|---|---|---|",
    ]
    for r in results:
        name = f"`{Path(r['spec']).name}` ({', '.join(r['objects'])})"
        for row in r["rows"]:
            ratio = row["onnx_fps"] / row["torch_fps"]
            lines.append(
                f"| {name} | {row['threads']} | {row['torch_fps']:.0f} | "
                f"{row['onnx_fps']:.0f} | {ratio:.2f}x |"
            )
    lines.append("")
    for r in results:
        lines.append(
            f"- `{Path(r['spec']).name}`: largest reward difference between the backends on "
            f"these frames {r['max_reward_diff']:.1e}, success agrees on "
            f"{100 * r['success_agree']:.0f} % of them; `lfd-nemo export` took "
            f"{r['export_s']:.1f} s ({r['graph_bytes'] / 1024:.0f} KiB graph)."
        )
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument(
        "--spec", type=Path, nargs="+", default=[SPEC], help="reward.json files (%(default)s)"
    )
    parser.add_argument("--frames", type=int, default=1024, help="frames timed per setting")
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--json", type=Path, help="write the figures here")
    parser.add_argument("--docs", type=Path, help="rewrite this markdown's 'onnx' section")
    args = parser.parse_args(argv)
    for spec in args.spec:
        if not spec.is_file():
            parser.error(f"no reward spec '{spec}': run 'lfd-nemo extract tasks/cow_top.yaml'")
    result = [measure(spec, args.frames, args.threads) for spec in args.spec]
    text = markdown(result)
    print(text)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=1) + "\n")
    if args.docs:
        from benchmarks.run_all import replace_block

        doc = args.docs.read_text()
        args.docs.write_text(replace_block(doc, "onnx", text, after="speed"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
