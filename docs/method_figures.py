"""Make the figures of docs/method.md from a trained detector (needs matplotlib, dev extra).

    python docs/method_figures.py DET.pt [--object cow] [--out docs/]

Writes ``method_heatmaps.png`` (spatial-softmax heatmaps over test frames of the bundled
rearrange video, with the detection and the ground truth) and ``method_losses.png`` (the
training loss terms per step and the validation loss of the kept run).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from lfd_nemo.detector import Detector  # noqa: E402
from lfd_nemo.video import read_video  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def heatmap_figure(det: Detector, obj: str, out: Path, n: int = 6) -> None:
    video = ROOT / "demos/test/rearrange.mp4"
    gt = json.loads(video.with_suffix(".json").read_text())["objects"][obj]
    visible = np.flatnonzero(np.array(gt["visible"], bool))
    idx = visible[np.linspace(0, len(visible) - 1, n + 2).astype(int)[1:-1]]
    frames = read_video(video).frames[idx]
    hm = det.heatmaps(frames)  # (n, h, w)
    d = det.detect(frames)
    fig, axes = plt.subplots(2, n // 2, figsize=(3.2 * n // 2, 5.0))
    for ax, f, h, xy, i in zip(axes.flat, frames, hm, d.xy, idx, strict=True):
        H, W = f.shape[:2]
        ax.imshow(f)
        # softmax maps are nearly one-hot: show log p over its top 20 nats instead
        logp = np.log(np.maximum(h, 1e-30))
        shown = np.clip((logp - logp.max() + 20) / 20, 0, 1)
        ax.imshow(shown, cmap="magma", alpha=0.5, extent=(-0.5, W - 0.5, H - 0.5, -0.5))
        ax.plot(*gt["xy"][i], "o", mfc="none", mec="lime", ms=12, mew=1.5, label="truth")
        ax.plot(*xy, "+", color="cyan", ms=12, mew=2, label="detection")
        ax.set_title(f"frame {i}", fontsize=9)
        ax.axis("off")
    axes.flat[0].legend(loc="lower left", fontsize=7)
    fig.suptitle(
        f"{obj} detector on rearrange: log p heatmap (top 20 nats), detection (+), truth (o)",
        fontsize=10,
    )
    fig.tight_layout()
    fig.savefig(out, dpi=90)
    plt.close(fig)


def loss_figure(det: Detector, out: Path) -> None:
    losses = det.metadata["losses"]
    cfg = det.metadata["config"]
    weights = {
        "variation": cfg["w_variation"],
        "slowness": cfg["w_slowness"],
        "presence": cfg["w_presence"],
    }
    fig, ax = plt.subplots(figsize=(7, 3.6))
    k = 10
    for name, w in weights.items():
        y = np.convolve(np.asarray(losses[name]) * w, np.ones(k) / k, mode="valid")
        y = np.maximum(y, 1e-6)  # presence reaches 0 in float32; keep it on the log axis
        ax.plot(np.arange(len(y)) + k, y, label=f"{w:g} x {name}")
    val = np.asarray(det.metadata["val_losses"])
    ax.plot(val[:, 0], val[:, 1], "k.-", label="validation (total)")
    ax.axvline(det.metadata["best_step"], color="grey", ls=":", label="kept checkpoint")
    ax.set_xlabel("step of the kept run (10-step mean)")
    ax.set_ylabel("weighted loss")
    ax.set_yscale("log")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out, dpi=90)
    plt.close(fig)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("detector", type=Path)
    p.add_argument("--object", default="cow")
    p.add_argument("--out", type=Path, default=ROOT / "docs")
    args = p.parse_args()
    det = Detector.load(args.detector)
    heatmap_figure(det, args.object, args.out / "method_heatmaps.png")
    loss_figure(det, args.out / "method_losses.png")


if __name__ == "__main__":
    main()
