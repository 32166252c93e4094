"""lfd-nemo: learn what a task is from a few videos, with no image annotation.

NEMO (Jonschkowski & Stone, "Towards Object Detection from Motion") learns one object
detector per object from a video of the object moving and videos of the scene without it;
demonstrations read through those detectors give a goal spec and a reward function.

The public API is imported lazily, so ``import lfd_nemo`` stays cheap for the CLI.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

_EXPORTS = {
    "InputError": "lfd_nemo.errors",
    "Video": "lfd_nemo.video",
    "read_video": "lfd_nemo.video",
    "Detections": "lfd_nemo.detections",
    "Detector": "lfd_nemo.detector",
    "TrainConfig": "lfd_nemo.train",
    "train_detector": "lfd_nemo.train",
    "TaskConfig": "lfd_nemo.config",
    "GoalSpec": "lfd_nemo.spec",
    "RewardSpec": "lfd_nemo.spec",
    "RewardFunction": "lfd_nemo.reward",
    "extract": "lfd_nemo.pipeline",
}

__all__ = [
    "Detections",
    "Detector",
    "GoalSpec",
    "InputError",
    "RewardFunction",
    "RewardSpec",
    "TaskConfig",
    "TrainConfig",
    "Video",
    "__version__",
    "extract",
    "read_video",
    "train_detector",
]

if TYPE_CHECKING:
    from lfd_nemo.config import TaskConfig
    from lfd_nemo.detections import Detections
    from lfd_nemo.detector import Detector
    from lfd_nemo.errors import InputError
    from lfd_nemo.pipeline import extract
    from lfd_nemo.reward import RewardFunction
    from lfd_nemo.spec import GoalSpec, RewardSpec
    from lfd_nemo.train import TrainConfig, train_detector
    from lfd_nemo.video import Video, read_video


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'lfd_nemo' has no attribute {name!r}")
