"""Frames/s of the exported reward (onnxruntime) against the torch reward, same frames.

    .venv/bin/lfd-nemo extract tasks/cow_top.yaml          # once: out/cow_top/reward.json
    .venv/bin/python -m benchmarks.onnx_speed [--spec out/cow_top/reward.json] \\
        [--frames 1024] [--threads 1 2] [--json OUT.json] [--docs docs/benchmarks.md]

The reward spec is exported to a temporary ``reward.onnx`` (the export is timed too); then
for each thread count, ``RewardFunction.rewards`` on the tabletop test video's 320x240
frames in batches of 256 with the torch backend (``torch.set_num_threads``) and with the
onnx backend (onnxruntime's intra-op threads), repeated to ``--frames`` frames after a
warm-up, in one process, so the ratios compare like with like. It also prints how far the
two backends' rewards are apart on those frames. With ``--docs`` it rewrites the generated
section ``onnx`` of that markdown file. Figures to read, not assertions: other processes
on the machine slow them down.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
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


def reward_fps(rf: RewardFunction, frames: np.ndarray, total: int) -> float:
    """Frames/s of ``rf.rewards`` on ``frames`` (``(B, H, W, 3) uint8``), repeated."""
    rf.rewards(frames[:16])  # warm-up: oneDNN primitives, onnxruntime's first run
    done, t = 0, time.perf_counter()
    while done < total:
        rf.rewards(frames)
        done += len(frames)
    return done / (time.perf_counter() - t)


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
            rows.append(
                {
                    "threads": n,
                    "torch_fps": reward_fps(rf_torch, frames, total),
                    "onnx_fps": reward_fps(rf_onnx, frames, total),
                }
            )
        want, got = rf_torch.evaluate(frames), rf_onnx.evaluate(frames)
    det = next(iter(rf_torch.detectors.values()))
    return {
        "spec": str(spec),
        "objects": rf_torch.objects,
        "frames": f"{len(frames)} frames of {VIDEO.relative_to(ROOT)} (320x240), batches of "
        f"{BATCH}, {total} timed per setting",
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

    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return (
        f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}, "
        f"torch {torch.__version__}, onnxruntime {onnxruntime.__version__}"
    )


def markdown(r: dict[str, Any]) -> str:
    lines = [
        "## The exported reward: onnxruntime vs torch",
        "",
        f"Measured by `python -m benchmarks.onnx_speed` on {r['date']} ({r['machine']}; "
        f"5-minute load average {r['load_5min']:.1f}): `RewardFunction.rewards` of "
        f"`{r['spec']}` (objects: {', '.join(r['objects'])}; {r['network']}) on "
        f"{r['frames']}, the same frames for both backends in one process.",
        "",
        "| threads | torch reward, frames/s | onnxruntime reward, frames/s | onnx / torch |",
        "|---|---|---|---|",
    ]
    for row in r["rows"]:
        ratio = row["onnx_fps"] / row["torch_fps"]
        lines.append(
            f"| {row['threads']} | {row['torch_fps']:.0f} | {row['onnx_fps']:.0f} | {ratio:.2f}x |"
        )
    lines += [
        "",
        f"- Same values: the largest reward difference between the backends on these frames "
        f"is {r['max_reward_diff']:.1e}; success agrees on {100 * r['success_agree']:.0f} % "
        f"of them.",
        f"- `lfd-nemo export` of this reward took {r['export_s']:.1f} s "
        f"({r['graph_bytes'] / 1024:.0f} KiB graph).",
    ]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--spec", type=Path, default=SPEC, help="reward.json (%(default)s)")
    parser.add_argument("--frames", type=int, default=1024, help="frames timed per setting")
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--json", type=Path, help="write the figures here")
    parser.add_argument("--docs", type=Path, help="rewrite this markdown's 'onnx' section")
    args = parser.parse_args(argv)
    if not args.spec.is_file():
        parser.error(f"no reward spec '{args.spec}': run 'lfd-nemo extract tasks/cow_top.yaml'")
    result = measure(args.spec, args.frames, args.threads)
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
