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
BACKGROUND_FRAMES = 200  # frames whose per-pixel median is the background
MAX_FOREGROUND = 0.5  # frames with more foreground are not used (a light change, a moved camera)
MAX_AREA = 0.25  # largest object mask, share of the frame
MIN_CELLS = 4  # smallest object mask, cells
UNKNOWN = 2  # motion target of a cell that moves but may be the hand, not the object


def evenly(n: int, k: int) -> np.ndarray:
    """At most `k` evenly spaced indices of `n` (sorted, unique)."""
    return np.unique(np.linspace(0, n - 1, min(n, k)).round().astype(int))


def _median(frames: np.ndarray) -> np.ndarray:
    return np.median(frames[evenly(len(frames), BACKGROUND_FRAMES)], axis=0).astype(np.float32)


def background(positive: np.ndarray, negatives: list[np.ndarray]) -> np.ndarray:
    """The scene without the object, from the training videos alone.

    Args:
        positive: ``(N, h, w, 3) uint8`` frames of the positive video.
        negatives: ``(M_k, h, w, 3) uint8`` frames of each negative video (same size).

    Returns:
        ``(h, w, 3) float32``: the per-pixel median of the negatives whose own median differs
        from the positive's on less than `SAME_VIEW` of the pixels (the object is absent
        there by definition, however long it stays in one place in the positive video);
        the positive's own median when none does.
    """
    own = _median(positive)
    same = [
        n
        for n in negatives
        if len(n) and (np.abs(_median(n) - own).max(axis=-1) > FOREGROUND_LEVEL).mean() < SAME_VIEW
    ]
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


def object_masks(fg: np.ndarray, peaks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The connected part of each frame's foreground under the location map's peak.

    Args:
        fg: ``(N, h, w) bool`` from `foreground`.
        peaks: ``(N, 2) int`` ``(row, col)`` of each frame's strongest cell.

    Returns:
        ``(masks (N, h, w) bool, ok (N,) bool)``: ``ok`` where the part is whole and alone:
        found within one cell of the peak, `MIN_CELLS` to `MAX_AREA` of the frame, not
        touching the border. Masks of frames that are not ok are empty.
    """
    n, h, w = fg.shape
    masks = np.zeros_like(fg)
    ok = np.zeros(n, dtype=bool)
    grow = np.ones((3, 3), np.uint8)
    for i in range(n):
        # parts closer than a cell are one part: an object next to the hand is not alone
        # (and a hand that the shadow test cut into pieces is one hand)
        count, labels = cv2.connectedComponents(cv2.dilate(fg[i].astype(np.uint8), grow), 8)
        if count <= 1:
            continue
        r, c = int(peaks[i, 0]), int(peaks[i, 1])
        near = labels[max(0, r - 1) : r + 2, max(0, c - 1) : c + 2]
        near = near[near > 0]
        if near.size == 0:
            continue
        part = (labels == int(np.bincount(near).argmax())) & fg[i]
        r0, c0, r1, c1 = mask_box(part)
        touches = r0 == 0 or c0 == 0 or r1 == h - 1 or c1 == w - 1
        if touches or not MIN_CELLS <= part.sum() <= MAX_AREA * h * w:
            continue
        masks[i] = fill_holes(part)
        ok[i] = True
    return masks, ok


def motion_targets(positive: np.ndarray, negatives: list[np.ndarray]) -> np.ndarray:
    """Per-cell targets of the extent head in every positive frame, from motion alone.

    Used to train the head with the network (``w_extent > 0``), before any location map
    exists to say which moving part is the object: so the object is the one part that is
    whole and alone (not touching the border, `MIN_CELLS` to `MAX_AREA` of the frame, and at
    least twice as large as any other such part).

    Args:
        positive: ``(N, h, w, 3) uint8`` positive frames.
        negatives: Each negative video's frames (for the background, `background`).

    Returns:
        ``(N, h, w) uint8``: 1 on the object, 0 where nothing moves (not the object),
        `UNKNOWN` on moving cells of frames where no part is the object for sure.
    """
    fg = foreground(positive, background(positive, negatives))
    n, h, w = fg.shape
    out = np.where(fg, UNKNOWN, 0).astype(np.uint8)
    grow = np.ones((3, 3), np.uint8)
    for i in range(n):
        count, labels, stats, _ = cv2.connectedComponentsWithStats(
            cv2.dilate(fg[i].astype(np.uint8), grow), connectivity=8
        )
        sizes = []
        for k in range(1, count):
            part = (labels == k) & fg[i]
            r0, c0, r1, c1 = mask_box(part) if part.any() else (0, 0, 0, 0)
            touches = r0 == 0 or c0 == 0 or r1 == h - 1 or c1 == w - 1
            if not touches and MIN_CELLS <= part.sum() <= MAX_AREA * h * w:
                sizes.append((int(part.sum()), k))
        sizes.sort(reverse=True)
        if sizes and (len(sizes) == 1 or sizes[0][0] >= 2 * sizes[1][0]):
            obj = fill_holes((labels == sizes[0][1]) & fg[i])
            out[i][obj] = 1
            out[i][(labels == sizes[0][1]) & ~obj] = 0  # dilation cells: not moving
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
    rows = np.flatnonzero(mask.any(axis=1))
    cols = np.flatnonzero(mask.any(axis=0))
    return int(rows[0]), int(cols[0]), int(rows[-1]), int(cols[-1])
