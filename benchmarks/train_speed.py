"""Training and inference speed of the spatial encoder: the paper's config vs the default.

Prints seconds per training step (one III-C minibatch: 5 b = 50 frames, forward, backward,
Adam) and inference frames per second for

- the paper's network, 8 blocks x 32 channels at 120x160, in fp32, and
- the default config (`TrainConfig()`: 4 blocks x 16 channels at 60x80) on the fast path
  (bf16 autocast + channels_last where the CPU supports bf16, else fp32),

and their ratio, in one run. Timings are wall clock on synthetic frames; they are figures to
read, not assertions (other processes on the machine slow them down).

    python benchmarks/train_speed.py [--steps 5] [--frames 512] [--threads N]
"""

from __future__ import annotations

import argparse
import time

import torch

from lfd_nemo.losses import nemo_losses
from lfd_nemo.model import (
    SpatialEncoder,
    autocast,
    resolve_precision,
    soft_argmax,
    spatial_softmax,
    to_input,
)
from lfd_nemo.train import TrainConfig, halving_rungs, schedule_steps


def _train_step_seconds(
    depth: int,
    channels: int,
    size: tuple[int, int],
    precision: str,
    steps: int,
    b: int = 10,
    half_blocks: int = 0,
) -> float:
    torch.manual_seed(0)
    model = SpatialEncoder(depth, channels, half_blocks=half_blocks)
    model = model.to(memory_format=torch.channels_last).train()
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    frames = torch.randint(0, 256, (5 * b, *size, 3), dtype=torch.uint8)

    def step() -> None:
        with autocast(precision):
            logits = model(to_input(frames))  # (5b, h, w)
        z = soft_argmax(spatial_softmax(logits))
        terms = nemo_losses(
            (z[:b], z[b : 2 * b]),
            (z[2 * b : 3 * b], z[3 * b : 4 * b]),
            logits[2 * b : 4 * b],
            logits[4 * b :],
        )
        opt.zero_grad(set_to_none=True)
        terms["total"].backward()
        opt.step()

    step()  # warm-up: oneDNN primitive creation
    t = time.perf_counter()
    for _ in range(steps):
        step()
    return (time.perf_counter() - t) / steps


@torch.inference_mode()
def _inference_fps(
    depth: int,
    channels: int,
    size: tuple[int, int],
    precision: str,
    frames: int,
    half_blocks: int = 0,
) -> float:
    torch.manual_seed(0)
    model = SpatialEncoder(depth, channels, half_blocks=half_blocks)
    model = model.to(memory_format=torch.channels_last).eval()
    x = to_input(torch.randint(0, 256, (min(frames, 256), *size, 3), dtype=torch.uint8))

    def net() -> None:  # as detection runs it: batch norms folded (`model.mirror_mean_maps`)
        model.head(model.features(x, fold=True))

    with autocast(precision):
        net()  # warm-up
        done, t = 0, time.perf_counter()
        while done < frames:
            net()
            done += x.shape[0]
    return done / (time.perf_counter() - t)


def measure(steps: int = 5, frames: int = 1024) -> dict:
    """Training s/step and inference frames/s of the paper's config (fp32) and the default.

    Args:
        steps: timed training steps per config (after one warm-up step).
        frames: frames timed for inference per config (in batches of up to 256).

    Returns:
        ``{"torch", "threads", "cpu_capability", "fast_path", "steps", "frames", "rows":
        [{"config", "precision", "s_per_step", "fps"}, paper first], "train_ratio",
        "fps_ratio", "default_steps"}``.
    """
    default = TrainConfig()
    fast = resolve_precision(default.precision)
    size = default.input_size((320, 240))  # the demo world's frames
    configs = [
        ("paper: 8 blocks x 32 ch @ 120x160", 8, 32, (120, 160), "fp32"),
        (
            f"default: {default.depth} blocks x {default.channels} ch @ {size[0]}x{size[1]}",
            default.depth,
            default.channels,
            size,
            fast,
        ),
    ]
    rows = []
    for name, depth, channels, size, precision in configs:
        rows.append(
            {
                "config": name,
                "precision": precision,
                "s_per_step": _train_step_seconds(depth, channels, size, precision, steps),
                "fps": _inference_fps(depth, channels, size, precision, frames),
            }
        )
    paper, ours = rows
    return {
        "torch": torch.__version__,
        "threads": torch.get_num_threads(),
        "cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "fast_path": fast,
        "steps": steps,
        "frames": frames,
        "rows": rows,
        "train_ratio": paper["s_per_step"] / ours["s_per_step"],
        "fps_ratio": ours["fps"] / paper["fps"],
        "default_steps": schedule_steps(default.restarts, halving_rungs(default), default.steps),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=5, help="timed training steps per config")
    parser.add_argument("--frames", type=int, default=1024, help="frames timed for inference")
    parser.add_argument("--threads", type=int, default=None, help="torch threads (default all)")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    r = measure(args.steps, args.frames)
    print(
        f"torch {r['torch']}, {r['threads']} threads, cpu capability {r['cpu_capability']}, "
        f"fast path {r['fast_path']}"
    )
    for row in r["rows"]:
        print(
            f"{row['config']:36s} {row['precision']:5s} {row['s_per_step']:8.3f} s/step  "
            f"{row['fps']:9.1f} frames/s (inference)"
        )
    print(
        f"ratio default/paper: training {r['train_ratio']:.1f}x faster per step, inference "
        f"{r['fps_ratio']:.1f}x more frames/s"
    )
    s1 = r["rows"][1]["s_per_step"]
    print(
        f"default training: {r['default_steps']} steps (restarts and rungs included), "
        f"{s1 * r['default_steps']:.0f} s of steps"
    )


if __name__ == "__main__":
    main()
