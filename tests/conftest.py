"""Shared fixtures: small synthetic data that every test module can use."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pytest

# Headless MuJoCo everywhere the tests render (no display on CI machines).
os.environ.setdefault("MUJOCO_GL", "egl")

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"
REAL_VIDEOS = SHARED / "real_videos"


@pytest.fixture
def root() -> Path:
    return ROOT


# --------------------------------------------------------------------------------------------
# synthetic NEMO clip: a textured square moving smoothly over a textured background


@dataclass(frozen=True)
class SyntheticClip:
    """Paths of a synthetic positive/negative pair and the square's true centres.

    ``xy`` is ``(N, 2)`` float64 original pixels (x = column, y = row) of the square's centre
    in the positive clip; ``size`` is ``(width, height)``.
    """

    positive: Path  # .mp4 file
    negative: Path  # .mp4 file, same background, no square
    positive_dir: Path  # the positive clip as a folder of .png frames
    negative_dir: Path
    xy: np.ndarray
    size: tuple[int, int]


def make_synthetic_frames(
    n: int = 240, height: int = 96, width: int = 128, square: int = 12, seed: int = 0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(positive (n, H, W, 3) uint8, negative (n, H, W, 3) uint8, xy (n, 2) float64)``."""
    rng = np.random.default_rng(seed)
    coarse = rng.uniform(40, 200, size=(height // 8, width // 8, 3)).astype(np.float32)
    background = cv2.resize(coarse, (width, height), interpolation=cv2.INTER_CUBIC)
    background += rng.normal(0, 12, size=background.shape).astype(np.float32)
    checker = (np.indices((square, square)).sum(axis=0) // 3) % 2
    patch = np.where(checker[..., None] == 1, [230, 40, 40], [250, 220, 30]).astype(np.float32)
    t = np.arange(n)
    margin = square
    cx = (width - 1) / 2 + (width / 2 - margin) * np.sin(2 * np.pi * t / 97.0)
    cy = (height - 1) / 2 + (height / 2 - margin) * np.sin(2 * np.pi * t / 61.0 + 1.0)
    pos = np.empty((n, height, width, 3), dtype=np.uint8)
    neg = np.empty_like(pos)
    for i in range(n):
        noise = rng.normal(0, 3, size=background.shape).astype(np.float32)
        img = background + noise
        neg[i] = np.clip(img, 0, 255).astype(np.uint8)
        x0 = round(cx[i] - (square - 1) / 2)
        y0 = round(cy[i] - (square - 1) / 2)
        img = img.copy()
        img[y0 : y0 + square, x0 : x0 + square] = patch
        pos[i] = np.clip(img, 0, 255).astype(np.uint8)
        cx[i], cy[i] = x0 + (square - 1) / 2, y0 + (square - 1) / 2
    return pos, neg, np.stack([cx, cy], axis=1)


def unlearned(err: str) -> bool:
    """Whether `err` is extract's error for objects the demonstrations do not show (never
    detected, or at both ends of no demo), which tiny test detectors may give."""
    return "never detected" in err or "motion unknown" in err


def write_video(path: Path, frames: np.ndarray, fps: float = 15.0) -> Path:
    """Write ``(N, H, W, 3) uint8`` RGB frames as an mp4 (OpenCV's mp4v)."""
    h, w = frames.shape[1:3]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (w, h))
    for f in frames:
        writer.write(cv2.cvtColor(f, cv2.COLOR_RGB2BGR))
    writer.release()
    return path


def write_frame_folder(path: Path, frames: np.ndarray) -> Path:
    """Write frames as ``path/000000.png``, ... (RGB in, PNG on disk)."""
    path.mkdir(parents=True, exist_ok=True)
    for i, f in enumerate(frames):
        cv2.imwrite(str(path / f"{i:06d}.png"), cv2.cvtColor(f, cv2.COLOR_RGB2BGR))
    return path


@pytest.fixture(scope="session")
def synthetic_clip(tmp_path_factory: pytest.TempPathFactory) -> SyntheticClip:
    """A 240-frame 128x96 positive clip with a moving square and a negative clip without it."""
    d = tmp_path_factory.mktemp("synthetic")
    pos, neg, xy = make_synthetic_frames()
    return SyntheticClip(
        positive=write_video(d / "positive.mp4", pos),
        negative=write_video(d / "negative.mp4", neg),
        positive_dir=write_frame_folder(d / "positive_frames", pos),
        negative_dir=write_frame_folder(d / "negative_frames", neg),
        xy=xy,
        size=(pos.shape[2], pos.shape[1]),
    )


@pytest.fixture(scope="session")
def hostile_base(tmp_path_factory: pytest.TempPathFactory):
    """The tiny trained world of tests/test_hostile.py, shared with tests/test_faults.py."""
    from test_hostile import build_base

    return build_base(tmp_path_factory)
