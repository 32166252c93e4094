"""Shared fixtures: small synthetic data that every test module can use."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

# Headless MuJoCo everywhere the tests render (no display on CI machines).
os.environ.setdefault("MUJOCO_GL", "egl")

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"
REAL_VIDEOS = SHARED / "real_videos"


@pytest.fixture
def root() -> Path:
    return ROOT
