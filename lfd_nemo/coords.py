"""The one coordinate boundary: network coordinates ``z`` to original-frame pixels and back.

Inside the network a location is ``z = (u, v) in [-1, 1]^2``, ``u`` horizontal, ``v``
vertical, pixel-centre aligned: cell ``j`` of ``w`` columns has ``u = (2 j + 1) / w - 1``.
Pixels: ``x`` = column, ``y`` = row, origin at the centre of the top-left pixel. numpy only,
so that the ONNX backend (`lfd_nemo.onnx_backend`) needs no torch.
"""

from __future__ import annotations

from typing import Any

import numpy as np

# Relative difference of width / height above which two frame sizes are taken for two
# cameras': rounding a resize changes it by well under 1 %.
ASPECT_TOLERANCE = 0.02


def other_aspect(size: tuple[int, int], reference: tuple[int, int]) -> bool:
    """Whether ``(width, height)`` `size` has another aspect ratio than `reference`'s.

    Frames are resized to the network's input without keeping their aspect ratio, so a
    video of another aspect ratio (another camera, a phone turned) reaches the detector
    squashed; sizes within `ASPECT_TOLERANCE` (an encoder's 1088 rows for 1080) are the same.
    """
    (w, h), (rw, rh) = size, reference
    return abs((w / h) / (rw / rh) - 1.0) > ASPECT_TOLERANCE


def z_to_pixels(z: Any, size: tuple[int, int]) -> np.ndarray:
    """Normalised network coordinates to original-frame pixels.

    Args:
        z: ``(N, 2)`` ``(u, v)`` in ``[-1, 1]``.
        size: ``(width, height)`` of the original frame in pixels.

    Returns:
        ``(N, 2)`` float64 ``(x, y)``: x = column, y = row, origin at the top-left pixel centre.
    """
    if hasattr(z, "detach"):  # a torch tensor (not imported here: the onnx backend has none)
        z = z.detach().float().cpu().numpy()
    z = np.asarray(z, dtype=np.float64)
    wh = np.asarray(size, dtype=np.float64)
    return (z + 1.0) / 2.0 * wh - 0.5


def box_to_pixels(box: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Normalised box edges to original-frame pixel boxes.

    Args:
        box: ``(N, 4)`` ``(u0, v0, u1, v1)``: the left, top, right and bottom edges in z
            (a box of whole cells has ``u0 = 2 j0 / w - 1`` and ``u1 = 2 (j1 + 1) / w - 1``).
        size: ``(width, height)`` of the original frame in pixels.

    Returns:
        ``(N, 4)`` float64 ``(x0, y0, x1, y1)``: the outermost pixels inside the box
        (inclusive, as a segmentation's bounding box), x = column, y = row. A box narrower
        than a pixel (a one-cell part in a frame of under 2 px per cell) is its centre:
        ``x0 = x1``, inside the frame, never ``x0 > x1``.
    """
    box = np.asarray(box, dtype=np.float64).reshape(-1, 4)
    lo = z_to_pixels(box[:, :2], size) + 0.5  # an edge is half a pixel before the first centre
    hi = z_to_pixels(box[:, 2:], size) - 0.5
    thin = hi < lo
    mid = np.clip((lo + hi) / 2, 0.0, np.asarray(size, dtype=np.float64) - 1.0)
    lo, hi = np.where(thin, mid, lo), np.where(thin, mid, hi)
    return np.concatenate([lo, hi], axis=1)


def pixels_to_z(xy: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Inverse of `z_to_pixels`: ``(N, 2)`` pixels of a ``(width, height)`` frame to z."""
    xy = np.asarray(xy, dtype=np.float64)
    wh = np.asarray(size, dtype=np.float64)
    return (xy + 0.5) / wh * 2.0 - 1.0
