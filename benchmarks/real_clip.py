"""Labels for the real person clip: who is in which frame, and roughly where.

The clip (``../shared/real_videos/one-by-one-person-detection.mp4``, 768x432, 10 fps, 1394
frames) is filmed by a static camera in a room that is empty at the start, between visitors
and at the end; one person at a time walks up to a table, stands and leaves. It has no
annotation, so this module labels it with a simple rule (all steps at 1/`scale` resolution):

1. **Background**: the per-pixel median of the first `background_frames` frames, which
   must show the empty room.
2. **Foreground**: pixels whose largest per-channel absolute difference from the background
   exceeds `diff_threshold` (of 255). **Shadow**: foreground pixels that are a darker copy
   of the background (brightness ratio in `shadow_ratio`, normalised-rgb chromaticity
   within `shadow_chroma`): a person who has just left still casts one on the floor.
3. **Cleanup**: a morphological opening (removes speckle from sensor noise and exposure
   flicker) then a closing (fills holes in clothes that match the wall or floor).
4. **Label**: the largest blob of foreground-without-shadow, as a fraction of the frame,
   of at least `present_area` -> a person is present; the largest blob of all foreground
   below `empty_area` -> empty room; anything else (a shadow alone, a sliver of a person
   at the edge) -> ambiguous, used neither for training nor for testing.
5. **Position**: the centroid of the largest foreground blob (shadow included, so grey
   clothes that look like a shadow on the white wall are not cut out), in original pixels
   (the person's centre of mass, near the hips), with the blob's bounding box.
6. **Visitors and split**: maximal runs of present frames of at least `min_run` frames are
   visitors. Whole visitors go to the test split (every `test_every`-th visitor starting at
   `test_offset`, or the `test_visitors` named), as do the empty-room gaps that follow
   them, so no test frame is a neighbour of a training frame. `guard` frames at each label
   change are dropped.

Known failure modes (checked on this clip by eye, see ``docs/benchmarks.md``):
- Auto-exposure changes when a dark-clothed person fills the view: the whole wall shifts in
  brightness. The opening removes the thin speckle this causes, but a strong change could
  merge with the person's blob and move the centroid.
- The person's shadow on the floor and their reflection in the window count as foreground:
  the blob (and its centroid) extends a little below the feet.
- A person who enters from the image edge is labelled present once enough of them shows
  (`present_area`); a smaller sliver is ambiguous and excluded.
- The rule assumes a static camera and one person at a time; it is not a person detector.
- Centroid vs the point a detector locks onto: NEMO may learn the head or the torso, several
  tens of pixels from the centroid. `inside_box` (the detection lies in the person's box) is
  therefore reported next to the distance error.

Use from Python (the detector engineer's real-clip check uses the same labels)::

    labels = label_clip(REAL_CLIP)
    pos, neg, test = labels.split()   # frame indices
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

#: The clip, relative to the repository root.
REAL_CLIP = (
    Path(__file__).resolve().parents[1].parent
    / "shared/real_videos/one-by-one-person-detection.mp4"
)


@dataclass(frozen=True)
class RealClipConfig:
    """The labelling rule's parameters (the defaults are the documented rule)."""

    scale: int = 4  # work at 1/scale of the original resolution (768x432 -> 192x108)
    background_frames: int = 40  # frames at the start that show the empty room (4 s at 10 fps)
    diff_threshold: int = 30  # max per-channel |frame - background| that marks foreground, 0-255
    shadow_ratio: tuple[float, float] = (0.4, 0.95)  # brightness / background range of a shadow
    shadow_chroma: float = 0.03  # max normalised-rgb difference of a shadow from the background
    open_px: int = 3  # side of the opening's elliptical kernel, working pixels
    close_px: int = 7  # side of the closing's elliptical kernel, working pixels
    present_area: float = 0.02  # largest non-shadow blob / frame area: a person is present
    empty_area: float = 0.001  # largest foreground blob / frame area below it: empty room
    min_run: int = 5  # shortest run of present frames that counts as a visitor, frames
    test_every: int = 3  # every test_every-th visitor (and the gap after it) is a test visitor
    test_offset: int = 1  # index of the first test visitor (0-based)
    test_visitors: tuple[int, ...] | None = None  # explicit test visitors (overrides the two above)
    guard: int = 3  # frames dropped on both sides of every label change, frames

    def __post_init__(self) -> None:
        from lfd_nemo.errors import InputError

        checks = {
            "scale": self.scale >= 1,
            "background_frames": self.background_frames >= 1,
            "diff_threshold": 0 < self.diff_threshold < 255,
            "shadow_ratio": 0 <= self.shadow_ratio[0] <= self.shadow_ratio[1] <= 1,
            "shadow_chroma": self.shadow_chroma >= 0,
            "open_px": self.open_px >= 1,
            "close_px": self.close_px >= 1,
            "present_area": 0 < self.present_area < 1,
            "empty_area": 0 <= self.empty_area <= self.present_area,
            "min_run": self.min_run >= 1,
            "test_every": self.test_every >= 1,
            "test_offset": self.test_offset >= 0,
            "guard": self.guard >= 0,
            "test_visitors": self.test_visitors is None
            or all(isinstance(i, int) and i >= 0 for i in self.test_visitors),
        }
        for name, ok in checks.items():
            if not ok:
                raise InputError(f"RealClipConfig.{name}={getattr(self, name)!r} is out of range")


@dataclass(frozen=True)
class RealClipLabels:
    """Per-frame labels of the real clip.

    Attributes:
        width: original frame width, pixels.
        height: original frame height, pixels.
        present: (N,) bool, a person is in the frame.
        empty: (N,) bool, the room is empty (``present | empty`` is False: ambiguous).
        xy: (N, 2) float64 centroid of the person's blob, original pixels; NaN if not present.
        box: (N, 4) float64 inclusive ``[x0, y0, x1, y1]`` of that blob, original pixels;
            NaN if not present.
        area: (N,) float64 largest non-shadow foreground blob area / frame area.
        visitors: ``[start, end)`` frame range of each visitor, in order.
        test_visitors: indices into ``visitors`` of the test visitors.
        guard: frames dropped at label changes (from the config).
    """

    width: int
    height: int
    present: np.ndarray
    empty: np.ndarray
    xy: np.ndarray
    box: np.ndarray
    area: np.ndarray
    visitors: list[tuple[int, int]]
    test_visitors: list[int]
    guard: int

    @property
    def num_frames(self) -> int:
        return len(self.present)

    def relative_area(self) -> np.ndarray:
        """(N,) float64: blob area / the median area of its visitor, clipped to 1 (0 outside
        visitors); how much of the person is in view (it is small while they walk in)."""
        out = np.zeros(self.num_frames)
        for a, b in self.visitors:
            med = float(np.median(self.area[a:b]))
            if med > 0:
                out[a:b] = np.minimum(1.0, self.area[a:b] / med)
        return out

    def test_mask(self) -> np.ndarray:
        """(N,) bool: frames of the test visitors and of the empty gaps right after them."""
        mask = np.zeros(self.num_frames, dtype=bool)
        for i in self.test_visitors:
            start, _ = self.visitors[i]
            nxt = self.visitors[i + 1][0] if i + 1 < len(self.visitors) else self.num_frames
            mask[start:nxt] = True
        return mask

    def split(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Frame indices ``(train_positive, train_negative, test)``.

        ``test`` holds both present and empty frames of the test part; frames near a label
        change (``guard``) and ambiguous frames are in none of the three.
        """
        label = np.where(self.present, 1, np.where(self.empty, 0, -1))
        keep = label >= 0
        change = np.flatnonzero(np.diff(label) != 0)
        for c in change:
            keep[max(0, c + 1 - self.guard) : c + 1 + self.guard] = False
        test = self.test_mask()
        train_pos = np.flatnonzero(keep & ~test & self.present)
        train_neg = np.flatnonzero(keep & ~test & self.empty)
        return train_pos, train_neg, np.flatnonzero(keep & test)

    def to_ground_truth(self, video: str = REAL_CLIP.name, fps: float = 10.0) -> dict:
        """The labels in the demo world's ground-truth format, for the benchmark.

        Only frames of the test split are ``visible``; ``segments`` are the test visitors
        (a baseline is re-initialised for each new person) and ``train_frames`` the
        training frames (positive and negative).
        """
        train_pos, train_neg, test = self.split()
        in_test = np.zeros(self.num_frames, dtype=bool)
        in_test[test] = True
        visible = in_test & self.present

        def rows(a: np.ndarray) -> list:
            return [
                None if not np.isfinite(r).all() else [round(float(v), 2) for v in r] for r in a
            ]

        return {
            "schema": "lfd-nemo/ground-truth/1",
            "video": video,
            "fps": fps,
            "frame_size": {"width": self.width, "height": self.height},
            "num_frames": self.num_frames,
            "seed": None,
            "labelled_by": "benchmarks/real_clip.py (background difference, largest blob)",
            "objects": {
                "person": {
                    "xy": rows(self.xy),
                    "visible": visible.tolist(),
                    "visible_fraction": [round(float(a), 4) for a in self.relative_area()],
                    "box": rows(self.box),
                }
            },
            "segments": [list(self.visitors[i]) for i in self.test_visitors],
            "train_frames": sorted(int(t) for t in np.concatenate([train_pos, train_neg])),
        }


def read_small(path: str | Path, scale: int) -> tuple[np.ndarray, tuple[int, int]]:
    """Decode a video at 1/scale resolution (INTER_AREA).

    Returns:
        ``(frames, (width, height))``: (N, H/scale, W/scale, 3) uint8 BGR and the original size.

    Raises:
        lfd_nemo.errors.InputError: missing or undecodable video.
    """
    from lfd_nemo.errors import InputError

    path = Path(path)
    if not path.is_file():
        raise InputError(f"real clip '{path}' not found: it lives in ../shared/real_videos/")
    cap = cv2.VideoCapture(str(path))
    width = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH))
    height = int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
    size = (max(1, width // scale), max(1, height // scale))
    frames = []
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        frames.append(cv2.resize(frame, size, interpolation=cv2.INTER_AREA))
    cap.release()
    if not frames:
        raise InputError(f"real clip '{path}' could not be decoded: check the file")
    return np.stack(frames), (width, height)


def label_frames(
    frames: np.ndarray, original_size: tuple[int, int], config: RealClipConfig | None = None
) -> RealClipLabels:
    """Apply the labelling rule (module docstring) to frames at working resolution.

    Args:
        frames: (N, h, w, 3) uint8, colour order irrelevant, at 1/scale of the original.
        original_size: ``(width, height)`` of the original frames, pixels.
        config: the rule's parameters.

    Returns:
        The labels, positions in original pixels.

    Raises:
        lfd_nemo.errors.InputError: fewer frames than ``config.background_frames``.
    """
    from lfd_nemo.errors import InputError

    cfg = config or RealClipConfig()
    n, h, w = frames.shape[:3]
    if n <= cfg.background_frames:
        raise InputError(
            f"clip has {n} frames, the rule needs more than background_frames="
            f"{cfg.background_frames} (empty-room frames at the start)"
        )
    background = np.median(frames[: cfg.background_frames], axis=0).astype(np.float32)
    bg_sum = background.sum(axis=2) + 1.0
    bg_chroma = background / bg_sum[..., None]
    k_open = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (cfg.open_px, cfg.open_px))
    k_close = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (cfg.close_px, cfg.close_px))

    def largest_blob(mask: np.ndarray) -> tuple[int, np.ndarray, np.ndarray]:
        mask = cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_OPEN, k_open)
        mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, k_close)
        count, _, stats, centroids = cv2.connectedComponentsWithStats(mask, connectivity=8)
        if count <= 1:
            return 0, stats[0], centroids[0]
        i = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
        return int(stats[i, cv2.CC_STAT_AREA]), stats[i], centroids[i]

    sx, sy = original_size[0] / w, original_size[1] / h
    xy = np.full((n, 2), np.nan)
    box = np.full((n, 4), np.nan)
    area = np.zeros(n)
    fg_area = np.zeros(n)
    for t in range(n):
        frame = frames[t].astype(np.float32)
        fg = np.abs(frame - background).max(axis=2) > cfg.diff_threshold
        f_sum = frame.sum(axis=2) + 1.0
        ratio = f_sum / bg_sum
        chroma = np.abs(frame / f_sum[..., None] - bg_chroma).max(axis=2)
        shadow = (ratio > cfg.shadow_ratio[0]) & (ratio < cfg.shadow_ratio[1])
        shadow &= chroma < cfg.shadow_chroma
        area[t] = largest_blob(fg & ~shadow)[0] / (h * w)
        pixels, stats, (cx, cy) = largest_blob(fg)
        fg_area[t] = pixels / (h * w)
        if pixels == 0:
            continue
        # working pixel centre c maps to original (c + 0.5) * s - 0.5 (pixel-centre convention)
        xy[t] = [(cx + 0.5) * sx - 0.5, (cy + 0.5) * sy - 0.5]
        x0, y0 = stats[cv2.CC_STAT_LEFT], stats[cv2.CC_STAT_TOP]
        x1, y1 = x0 + stats[cv2.CC_STAT_WIDTH], y0 + stats[cv2.CC_STAT_HEIGHT]
        box[t] = [x0 * sx, y0 * sy, x1 * sx - 1, y1 * sy - 1]
    present = area >= cfg.present_area
    empty = fg_area < cfg.empty_area
    xy[~present] = np.nan
    box[~present] = np.nan
    visitors = _runs(present, cfg.min_run)
    present_in_run = np.zeros(n, dtype=bool)
    for a, b in visitors:
        present_in_run[a:b] = True
    # short flickers of "present" outside any visitor are ambiguous, not positives
    flicker = present & ~present_in_run
    present = present_in_run
    xy[flicker] = np.nan
    box[flicker] = np.nan
    tests = (
        [i for i in cfg.test_visitors if i < len(visitors)]
        if cfg.test_visitors is not None
        else list(range(cfg.test_offset, len(visitors), cfg.test_every))
    )
    return RealClipLabels(
        width=int(original_size[0]),
        height=int(original_size[1]),
        present=present,
        empty=empty,
        xy=xy,
        box=box,
        area=area,
        visitors=visitors,
        test_visitors=tests,
        guard=cfg.guard,
    )


def _runs(mask: np.ndarray, min_len: int) -> list[tuple[int, int]]:
    """``[start, end)`` of the maximal runs of True in ``mask`` at least ``min_len`` long."""
    padded = np.concatenate([[False], mask, [False]]).astype(np.int8)
    edges = np.flatnonzero(np.diff(padded))
    return [
        (int(a), int(b)) for a, b in zip(edges[::2], edges[1::2], strict=True) if b - a >= min_len
    ]


def label_clip(
    path: str | Path = REAL_CLIP, config: RealClipConfig | None = None
) -> RealClipLabels:
    """Decode the clip at working resolution and label it (see the module docstring)."""
    cfg = config or RealClipConfig()
    frames, size = read_small(path, cfg.scale)
    return label_frames(frames, size, cfg)


def inside_box(xy: np.ndarray, box: np.ndarray, margin: float = 0.0) -> np.ndarray:
    """(N,) bool: point ``xy[i]`` lies in inclusive box ``box[i]`` grown by ``margin`` px."""
    x, y = xy[:, 0], xy[:, 1]
    with np.errstate(invalid="ignore"):
        return (
            (x >= box[:, 0] - margin)
            & (x <= box[:, 2] + margin)
            & (y >= box[:, 1] - margin)
            & (y <= box[:, 3] + margin)
        )


def write_ground_truth(labels: RealClipLabels, path: str | Path) -> Path:
    """Write `RealClipLabels.to_ground_truth` atomically; returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(labels.to_ground_truth()))
    tmp.replace(path)
    return path


def summary(labels: RealClipLabels) -> dict[str, object]:
    """Counts that describe a labelling (for the docs and the log)."""
    pos, neg, test = labels.split()
    return {
        "frames": labels.num_frames,
        "present": int(labels.present.sum()),
        "empty": int(labels.empty.sum()),
        "ambiguous": int((~labels.present & ~labels.empty).sum()),
        "visitors": labels.visitors,
        "test_visitors": labels.test_visitors,
        "train_positive": len(pos),
        "train_negative": len(neg),
        "test_present": int(labels.present[test].sum()),
        "test_empty": int(labels.empty[test].sum()),
        "diagonal_px": math.hypot(labels.width, labels.height),
    }


def contact_sheet(
    labels: RealClipLabels,
    path: str | Path,
    clip: str | Path = REAL_CLIP,
    count: int = 12,
    detections: np.ndarray | None = None,
    present: np.ndarray | None = None,
) -> Path:
    """A JPEG/PNG grid of evenly spaced frames with their labels, to check the rule by eye.

    Green box + red dot: the label's box and position; grey title: empty or ambiguous;
    a blue dot: ``detections[t]`` when given ((N, 2) original pixels, e.g. NEMO's; NaN
    where there is none): then the frames are picked among those with a detection. With
    ``present`` ((N,) bool, the detector's own presence call), the dot is drawn only where
    the detector says the object is there; elsewhere the title says ``NEMO: absent``, as
    an estimate the detector itself rejects is no location.
    """
    if detections is None:
        pool = np.arange(labels.num_frames)
    else:  # frames that have a detection (the test split)
        pool = np.flatnonzero(np.isfinite(detections).all(axis=1))
    picks = set(pool[np.linspace(0, len(pool) - 1, count).round().astype(int)].tolist())
    cap = cv2.VideoCapture(str(clip))
    tiles = []
    t = 0
    while len(tiles) < len(picks):
        ok, frame = cap.read()
        if not ok:
            break
        if t in picks:
            if labels.present[t]:
                x0, y0, x1, y1 = labels.box[t].astype(int)
                cv2.rectangle(frame, (x0, y0), (x1, y1), (0, 200, 0), 3)
                cv2.circle(frame, tuple(int(v) for v in labels.xy[t]), 9, (0, 0, 255), -1)
                tag = "person"
            else:
                tag = "empty" if labels.empty[t] else "ambiguous"
            if detections is not None and np.isfinite(detections[t]).all():
                if present is None or bool(present[t]):
                    cv2.circle(frame, tuple(int(v) for v in detections[t]), 9, (255, 0, 0), -1)
                else:
                    tag += ", NEMO: absent"
            cv2.putText(
                frame, f"{t}: {tag}", (12, 44), cv2.FONT_HERSHEY_SIMPLEX, 1.4, (40, 40, 40), 3
            )
            tiles.append(cv2.resize(frame, (288, 162), interpolation=cv2.INTER_AREA))
        t += 1
    cap.release()
    while len(tiles) % 4:
        tiles.append(np.zeros_like(tiles[0]))
    sheet = np.vstack([np.hstack(tiles[i : i + 4]) for i in range(0, len(tiles), 4)])
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), sheet, [cv2.IMWRITE_PNG_COMPRESSION, 9])
    return path
