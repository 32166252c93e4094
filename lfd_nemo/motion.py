"""Motion masks: where the object is in the positive video, from its static background.

The positive video shows the object being moved around in an otherwise still scene, so what
differs from the scene without it is the object, or the hand that moves it. These masks are
the label-free supervision of the extent head (`lfd_nemo.extent`):

- `background`: the scene without the object: the per-pixel median of the negative videos
  that share the positive's view (the object is absent there by definition, however long
  it stands still in the positive video), else of the positive video itself;
- `foreground`: what differs from it by more than `FOREGROUND_LEVEL`, shadows (darker
  copies of the background) left out;
- `object_masks` (the part under a trained location map's peak) and `motion_targets` (before
  any map exists: the one part whole and alone) keep a part only when it is whole and
  alone: not touching the frame border (where the arm that carries it, or a person walking
  in, enters), `MIN_CELLS` to `MAX_AREA` of the frame, holes filled (`fill_holes`).

Frames and masks are at the network's input size: a pixel here is a network cell.
"""

from __future__ import annotations

import cv2
import numpy as np

FOREGROUND_LEVEL = 30  # foreground: differs from the background by more (0-255, any channel)
SHADOW_RATIO = (0.4, 0.95)  # a shadow's brightness / the background's
SHADOW_CHROMA = 0.03  # ... and its normalised-rgb difference from the background is below this
SAME_VIEW = 0.25  # a negative shares the positive's view: medians differ on less of the frame
SAME_CAMERA = 0.01  # ... and their thin differences (edges out of place) cover less of it
BACKGROUND_FRAMES = 200  # frames whose per-pixel median is the background
MAX_FOREGROUND = 0.5  # frames with more foreground are not used (a light change, a moved camera)
MAX_AREA = 0.25  # largest object mask, share of the frame
MIN_CELLS = 4  # smallest object mask, cells
UNKNOWN = 2  # motion target of a cell that moves but may be the hand, not the object
SIZE_RANGE = 3.0  # the object's part is within this factor of its median size (motion_targets)


def evenly(n: int, k: int) -> np.ndarray:
    """At most `k` evenly spaced indices of `n` (sorted, unique)."""
    return np.unique(np.linspace(0, n - 1, min(n, k)).round().astype(int))


def _median(frames: np.ndarray) -> np.ndarray:
    return np.median(frames[evenly(len(frames), BACKGROUND_FRAMES)], axis=0).astype(np.float32)


def same_view(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether two videos' medians ``(h, w, 3)`` show the scene from one camera.

    Things at rest in one of them (a person standing at the table, an object left in place)
    differ in blobs, on less than `SAME_VIEW` of the frame; a camera moved by a pixel makes
    thin differences along every edge instead, which an opening removes: more than
    `SAME_CAMERA` of the frame of those, and the videos do not share a background.
    """
    diff = (np.abs(a - b).max(axis=-1) > FOREGROUND_LEVEL).astype(np.uint8)
    blobs = cv2.morphologyEx(diff, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    return diff.mean() < SAME_VIEW and (diff & (1 - blobs)).mean() < SAME_CAMERA


def background(positive: np.ndarray, negatives: list[np.ndarray]) -> np.ndarray:
    """The scene without the object, from the training videos alone.

    Args:
        positive: ``(N, h, w, 3) uint8`` frames of the positive video.
        negatives: ``(M_k, h, w, 3) uint8`` frames of each negative video (same size).

    Returns:
        ``(h, w, 3) float32``: the per-pixel median of the negatives that share the
        positive's view (`same_view`: the object is absent there by definition, however
        long it stays in one place in the positive video); the positive's own median when
        none does (e.g. each video from a slightly moved camera).
    """
    own = _median(positive)
    same = [n for n in negatives if len(n) and same_view(_median(n), own)]
    if not same:
        return own
    per = max(1, BACKGROUND_FRAMES // len(same))
    return np.median(np.concatenate([n[evenly(len(n), per)] for n in same]), axis=0).astype(
        np.float32
    )


def foreground(frames: np.ndarray, bg: np.ndarray) -> np.ndarray:
    """Where each frame shows something the background does not, shadows left out.

    Args:
        frames: ``(N, h, w, 3) uint8``.
        bg: ``(h, w, 3) float32`` from `background`.

    Returns:
        ``(N, h, w) bool``; all false in a frame whose foreground covers more than
        `MAX_FOREGROUND` of it.
    """
    bg_sum = bg.sum(axis=-1) + 1.0
    bg_chroma = bg / bg_sum[..., None]
    out = np.empty(frames.shape[:3], dtype=bool)
    for i, f in enumerate(frames):  # per frame: a float copy of the whole video would be large
        f = f.astype(np.float32)
        diff = np.abs(f - bg).max(axis=-1) > FOREGROUND_LEVEL
        f_sum = f.sum(axis=-1) + 1.0
        ratio = f_sum / bg_sum
        chroma = np.abs(f / f_sum[..., None] - bg_chroma).max(axis=-1)
        shadow = (ratio > SHADOW_RATIO[0]) & (ratio < SHADOW_RATIO[1]) & (chroma < SHADOW_CHROMA)
        out[i] = diff & ~shadow
    out[out.reshape(len(out), -1).mean(axis=1) > MAX_FOREGROUND] = False
    return out


def _parts(fg: np.ndarray) -> tuple[int, np.ndarray]:
    """Connected parts of one ``(h, w) bool`` foreground; parts closer than a cell are one
    part (an object next to the hand is not alone, and a hand that the shadow test cut into
    pieces is one hand). Returns ``(count, labels)`` as `cv2.connectedComponents`."""
    return cv2.connectedComponents(cv2.dilate(fg.astype(np.uint8), np.ones((3, 3), np.uint8)), 8)


def _whole_and_alone(part: np.ndarray) -> bool:
    """Not touching the border, `MIN_CELLS` to `MAX_AREA` of the frame."""
    h, w = part.shape
    if not MIN_CELLS <= part.sum() <= MAX_AREA * h * w:
        return False
    r0, c0, r1, c1 = mask_box(part)
    return r0 > 0 and c0 > 0 and r1 < h - 1 and c1 < w - 1


def _of_typical_size(sizes: list[int]) -> np.ndarray:
    """``(K,) bool``: the sizes within a factor of `SIZE_RANGE` of their median (a stray piece
    of the arm's shadow, alone in one frame, is not the object)."""
    a = np.asarray(sizes, dtype=np.float64)
    if not len(a):
        return np.zeros(0, dtype=bool)
    typical = float(np.median(a))
    return (a >= typical / SIZE_RANGE) & (a <= typical * SIZE_RANGE)


def object_masks(fg: np.ndarray, peaks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The connected part of each frame's foreground under the location map's peak.

    Args:
        fg: ``(N, h, w) bool`` from `foreground`.
        peaks: ``(N, 2) int`` ``(row, col)`` of each frame's strongest cell.

    Returns:
        ``(masks (N, h, w) bool, ok (N,) bool)``: ``ok`` where the part within one cell of
        the peak is whole and alone and of the object's typical size (`_whole_and_alone`,
        `_of_typical_size`). Masks of frames that are not ok are empty.
    """
    n = fg.shape[0]
    found: list[tuple[int, np.ndarray]] = []
    for i in range(n):
        count, labels = _parts(fg[i])
        r, c = int(peaks[i, 0]), int(peaks[i, 1])
        near = labels[max(0, r - 1) : r + 2, max(0, c - 1) : c + 2]
        near = near[near > 0]
        if count <= 1 or near.size == 0:
            continue
        part = (labels == int(np.bincount(near).argmax())) & fg[i]
        if _whole_and_alone(part):
            found.append((i, part))
    masks = np.zeros_like(fg)
    ok = np.zeros(n, dtype=bool)
    for (i, part), keep in zip(
        found, _of_typical_size([int(p.sum()) for _, p in found]), strict=True
    ):
        if keep:
            masks[i], ok[i] = fill_holes(part), True
    return masks, ok


def motion_targets(positive: np.ndarray, negatives: list[np.ndarray]) -> np.ndarray:
    """Per-cell targets of the extent head in every positive frame, from motion alone.

    Used to train the head with the network (``w_extent > 0``), before any location map
    exists to say which moving part is the object: so the object is the one part that is
    whole and alone, at least twice as large as any other such part, and of the object's
    typical size (`_whole_and_alone`, `_of_typical_size`).

    Args:
        positive: ``(N, h, w, 3) uint8`` positive frames.
        negatives: Each negative video's frames (for the background, `background`).

    Returns:
        ``(N, h, w) uint8``: 1 on the object, 0 where nothing moves (not the object),
        `UNKNOWN` on moving cells of frames where no part is the object for sure.
    """
    fg = foreground(positive, background(positive, negatives))
    out = np.where(fg, UNKNOWN, 0).astype(np.uint8)
    found: list[tuple[int, np.ndarray]] = []
    for i in range(len(fg)):
        count, labels = _parts(fg[i])
        parts = [p for p in ((labels == k) & fg[i] for k in range(1, count)) if _whole_and_alone(p)]
        parts.sort(key=lambda p: -int(p.sum()))
        if parts and (len(parts) == 1 or parts[0].sum() >= 2 * parts[1].sum()):
            found.append((i, parts[0]))
    for (i, part), keep in zip(
        found, _of_typical_size([int(p.sum()) for _, p in found]), strict=True
    ):
        if keep:
            out[i][fill_holes(part)] = 1
    return out


def fill_holes(mask: np.ndarray) -> np.ndarray:
    """A ``(h, w) bool`` part with its holes filled: clothes or a label that match the
    background are still the object."""
    closed = cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8))
    outside = np.pad(closed == 0, 1, constant_values=True).astype(np.uint8)
    count, labels = cv2.connectedComponents(outside, 4)
    if count <= 1:
        return mask | (closed > 0)
    return mask | (labels[1:-1, 1:-1] != labels[0, 0])


def mask_box(mask: np.ndarray) -> tuple[int, int, int, int]:
    """``(row0, col0, row1, col1)`` inclusive cells of a non-empty ``(h, w)`` mask."""
    # OpenCV's bounding rectangle of the non-zero cells: ~6x faster than numpy's any/nonzero
    # (the extent readout takes about 16 boxes per frame)
    m = np.ascontiguousarray(mask)
    x, y, w, h = cv2.boundingRect(m.view(np.uint8) if m.dtype == bool else (m != 0).view(np.uint8))
    return y, x, y + h - 1, x + w - 1
