"""`Detections`: what a detector finds in N frames (both backends give it; no torch here)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Detections:
    """Per-frame detections of one object.

    Attributes:
        xy: ``(N, 2)`` float64 original-frame pixels, x = column, y = row: the centre of the
            object's mask with an extent head, else the location map's soft-argmax.
        confidence: ``(N,)`` float32, maximum pre-softmax activation.
        present: ``(N,)`` bool, ``confidence >= threshold`` of the detector.
        box: ``(N, 4)`` float64 ``(x0, y0, x1, y1)`` original-frame pixels, the outermost
            pixels of the object (inclusive), or None for a detector without an extent head.
    """

    xy: np.ndarray
    confidence: np.ndarray
    present: np.ndarray
    box: np.ndarray | None = None

    def __post_init__(self) -> None:
        n = self.xy.shape[0]
        if (
            self.xy.shape != (n, 2)
            or self.confidence.shape != (n,)
            or self.present.shape != (n,)
            or (self.box is not None and self.box.shape != (n, 4))
        ):
            raise ValueError(
                f"Detections shapes disagree: xy {self.xy.shape}, confidence "
                f"{self.confidence.shape}, present {self.present.shape}, box "
                f"{None if self.box is None else self.box.shape}"
            )

    def __len__(self) -> int:
        return int(self.xy.shape[0])
