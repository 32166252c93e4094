"""One colour per object in every view of the recording, chosen not to clash with the object.

A drawn marker in the object's own colour vanishes on it (a red marker on the red cube), so each
object gets the palette colour whose hue is furthest from the pixels around it: `object_colors`
measures the saturated hues near every present first-frame detection and assigns the palette
by minimum total clash (Hungarian assignment), ties broken by palette order. Black, white and
grey pixels (the cow, the cable) clash with nothing: their hue is undefined.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import cv2
import numpy as np
from scipy.optimize import linear_sum_assignment

RGB = tuple[int, int, int]

# Saturated, fairly dark colours: they stand out on a wooden table and, as label text, on the
# viewer's light label boxes (cyan, yellow and lime do not). The first ones are preferred when
# nothing clashes.
PALETTE: list[RGB] = [
    (225, 0, 200),  # magenta
    (0, 90, 255),  # blue
    (0, 150, 60),  # green
    (140, 40, 230),  # violet
    (215, 20, 40),  # red
    (0, 135, 150),  # teal
    (210, 95, 0),  # orange
    (255, 0, 110),  # rose
    (90, 110, 0),  # olive
]
ABSENT: RGB = (115, 115, 115)  # grey: a detection under the threshold, a not-relevant label
HUE_WIDTH_DEG = 40.0  # hues closer than this clash, linearly more the closer they are


def _hue_deg(rgb: np.ndarray) -> np.ndarray:
    """``(K, 3) uint8`` RGB -> hue ``(K,)`` in degrees and saturation * value ``(K,)`` in [0, 1]."""
    hsv = cv2.cvtColor(np.asarray(rgb, np.uint8).reshape(-1, 1, 3), cv2.COLOR_RGB2HSV)[:, 0]
    hue = hsv[:, 0].astype(np.float64) * 2.0  # OpenCV stores hue / 2 in uint8
    return hue, hsv[:, 1] / 255.0 * (hsv[:, 2] / 255.0)


def clash(pixels: np.ndarray, color: RGB) -> float:
    """How much a drawn colour clashes with an object's pixels, in [0, 1].

    Args:
        pixels: ``(K, 3) uint8`` RGB pixels of the object (and a little of what is around it).
        color: The candidate colour.

    Returns:
        Mean over pixels of (saturation * value) * (1 - hue distance / `HUE_WIDTH_DEG`), 0 for no
        pixels; grey, black and white pixels count for nothing.
    """
    if len(pixels) == 0:
        return 0.0
    hue, weight = _hue_deg(pixels)
    c_hue, _ = _hue_deg(np.array([color]))
    d = np.abs(hue - c_hue[0]) % 360.0
    d = np.minimum(d, 360.0 - d)
    return float(np.mean(weight * np.clip(1.0 - d / HUE_WIDTH_DEG, 0.0, 1.0)))


def object_colors(names: Sequence[str], pixels: Mapping[str, np.ndarray]) -> dict[str, RGB]:
    """A distinct palette colour per object, the least clashing overall.

    Args:
        names: The objects, in task order.
        pixels: Object -> ``(K, 3) uint8`` RGB pixels around its detections (missing: no
            clash with anything).

    Returns:
        Object -> RGB. Distinct while there are no more objects than palette colours; beyond
        that the palette is reused in order.
    """
    names = list(names)
    n_pal = len(PALETTE)
    colors: dict[str, RGB] = {}
    for start in range(0, len(names), n_pal):
        group = names[start : start + n_pal]
        cost = np.array(
            [[clash(pixels.get(n, np.zeros((0, 3), np.uint8)), c) for c in PALETTE] for n in group]
        )
        cost += 1e-3 * np.arange(n_pal) / n_pal  # prefer the palette's first colours on ties
        rows, cols = linear_sum_assignment(cost)
        colors.update({group[r]: PALETTE[c] for r, c in zip(rows, cols, strict=True)})
    return {n: colors[n] for n in names}


def patch_pixels(frame: np.ndarray, xy: Sequence[float], radius: int = 6) -> np.ndarray:
    """``(K, 3) uint8`` pixels of ``frame`` (``(H, W, 3)`` RGB) within `radius` px of `xy`."""
    h, w = frame.shape[:2]
    x, y = int(round(xy[0])), int(round(xy[1]))
    x0, x1 = max(0, x - radius), min(w, x + radius + 1)
    y0, y1 = max(0, y - radius), min(h, y + radius + 1)
    return np.asarray(frame[y0:y1, x0:x1]).reshape(-1, 3)
