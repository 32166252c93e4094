"""Demo statistics (paper section IV-B): where each object starts and ends, and whether it moved.

Every object's detector is applied to the first and the last frame of every demonstration.
Over demonstrations, the last-frame locations give the goal (mean, standard deviation,
covariance, 3-sigma); the mean first-to-last displacement says whether the object is
task-relevant (``motion_px >= relevance_px``, 10 px in the paper).

When the detector says an object is not present in an end frame (occluded by the hand,
say), the nearest frame within `FALLBACK_WINDOW` frames into the video where it is present
is used instead, and that is recorded. An object found nowhere near an end gets no location
there (``xy: null`` and a note): nothing is invented.

All locations are pixels of the original frame (x = column, y = row). Statistics are the
population (maximum-likelihood, ``ddof=0``) estimates over the demos where the object was found.

Outliers (an extension of the paper): a detector that locks onto another object in one
demo's last frame would drag the goal mean towards it and widen the 3-sigma ellipse until
almost anything succeeds. So with at least `MIN_DEMOS_FOR_OUTLIERS` last locations, one
whose distance from their median exceeds both `OUTLIER_SIGMAS` robust standard deviations
and `OUTLIER_SIGMAS` times the reward's smallest goal std (`min_std_px`) is marked
``outlier`` and left out of the goal and the motion, with a note. It stays in the spec.

Goal frames (issue 15): each relevant object's goal is then put in the frame where the demos
agree most, the image or another object (`lfd_nemo.frames`).
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from lfd_nemo.frames import choose_frames
from lfd_nemo.reward import default_min_std
from lfd_nemo.spec import (
    DemoEntry,
    EndDetection,
    EpisodeRef,
    FrameSize,
    GoalSpec,
    GoalStats,
    ObjectGoal,
    StartStats,
)

if TYPE_CHECKING:
    from lfd_nemo.detector import Detections

logger = logging.getLogger(__name__)

# frames searched from an end of a demo when the object is not present there (what
# `config.TaskConfig.check_videos` decodes of a frame-folder demo before training)
FALLBACK_WINDOW = 15
MIN_DEMOS_FOR_OUTLIERS = 4  # fewer last locations than this: no outlier test
OUTLIER_SIGMAS = 3.0  # an outlier is this many robust standard deviations from the median
# For a 2-D Gaussian with per-axis std s the distance to the centre has median s*sqrt(2 ln 2).
RAYLEIGH_MEDIAN = float(np.sqrt(2 * np.log(2)))


def outliers(points: np.ndarray, min_std_px: float) -> np.ndarray:
    """Which 2-D locations lie far from all the others (a robust 3-sigma test).

    Args:
        points: ``(K, 2)`` px.
        min_std_px: Smallest standard deviation the goal may have (px): nothing within
            ``OUTLIER_SIGMAS * min_std_px`` of the median is an outlier.

    Returns:
        ``(K,) bool``; all false for fewer than `MIN_DEMOS_FOR_OUTLIERS` points. Fewer than
        half the points can be outliers, as the scale is their median distance.
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if len(pts) < MIN_DEMOS_FOR_OUTLIERS:
        return np.zeros(len(pts), dtype=bool)
    d = np.linalg.norm(pts - np.median(pts, axis=0), axis=1)
    sigma = max(float(np.median(d)) / RAYLEIGH_MEDIAN, float(min_std_px))
    return d > OUTLIER_SIGMAS * sigma


def end_indices(num_frames: int, end: str, window: int = FALLBACK_WINDOW) -> list[int]:
    """Frame indices to search at one end of a video, nearest to that end first.

    Args:
        num_frames: Frames in the video (>= 1).
        end: ``"first"`` or ``"last"``.
        window: How many frames (including the end frame itself) may be searched.

    Returns:
        ``[0, 1, ..., window-1]`` for ``"first"``, ``[n-1, n-2, ..., n-window]`` for
        ``"last"``, clipped to the video.
    """
    if end not in ("first", "last"):
        raise ValueError(f"end must be 'first' or 'last', got {end!r}")
    k = max(1, min(window, num_frames))
    return list(range(k)) if end == "first" else [num_frames - 1 - i for i in range(k)]


def pick_end(detections: Detections, indices: Sequence[int], end: str) -> EndDetection:
    """The detection at the frame nearest to a video's end where the object is present.

    Args:
        detections: Detections of the frames `indices`, in that order (nearest first).
        indices: Frame indices the detections belong to; ``indices[0]`` is the end frame.
        end: ``"first"`` or ``"last"``, named in the notes.

    Returns:
        The end frame's detection if present there; else the nearest present frame's, with
        a note; else an `EndDetection` without a location and a note saying so.
    """
    present = np.asarray(detections.present, dtype=bool)
    if present.shape[0] != len(indices):
        raise ValueError(f"{present.shape[0]} detections for {len(indices)} frame indices")
    for i, frame in enumerate(indices):
        if present[i]:
            xy = detections.xy[i]
            note = None
            if i > 0:
                note = (
                    f"not detected in the {end} frame {indices[0]}; used frame {frame}, the "
                    f"nearest where it is"
                )
            box = detections.box
            return EndDetection(
                xy=(float(xy[0]), float(xy[1])),
                confidence=float(detections.confidence[i]),
                frame=int(frame),
                note=note,
                box=None if box is None else tuple(float(v) for v in box[i]),
            )
    span = f"frames {min(indices)}-{max(indices)}" if len(indices) > 1 else f"frame {indices[0]}"
    return EndDetection(
        xy=None, confidence=None, frame=None, note=f"not detected near the {end} frame ({span})"
    )


def locate_end(
    detect: Callable[[np.ndarray], Detections],
    frames: np.ndarray,
    indices: Sequence[int],
    end: str,
    at_end: Detections | None = None,
) -> EndDetection:
    """Detect an object at one end of a demo, searching the fallback window only if needed.

    Args:
        detect: A detector's ``detect``: ``(K, H, W, 3) uint8`` RGB -> `Detections`.
        frames: ``(K, H, W, 3) uint8`` frames `indices` of the video (nearest to the end first).
        indices: Their frame indices.
        end: ``"first"`` or ``"last"``.
        at_end: The detection of ``frames[0]`` if already computed (batched by the caller).
    """
    first = at_end if at_end is not None else detect(frames[:1])
    if bool(np.asarray(first.present)[0]) or len(indices) == 1:
        return pick_end(first, indices[:1], end)
    rest = detect(frames[1:])
    return pick_end(_concat([first, rest]), indices, end)


def _take(d: Detections, i: int) -> Detections:
    box = d.box
    return type(d)(
        xy=d.xy[i : i + 1],
        confidence=d.confidence[i : i + 1],
        present=d.present[i : i + 1],
        box=None if box is None else box[i : i + 1],
    )


def _concat(parts: Sequence[Detections]) -> Detections:
    boxes = [p.box for p in parts]
    return type(parts[0])(
        xy=np.concatenate([p.xy for p in parts]),
        confidence=np.concatenate([p.confidence for p in parts]),
        present=np.concatenate([p.present for p in parts]),
        box=None if any(b is None for b in boxes) else np.concatenate(boxes),
    )


def location_stats(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean, standard deviation and covariance of 2-D locations (population estimates).

    Args:
        points: ``(K, 2) float`` px, K >= 1.

    Returns:
        ``mean (2,)``, ``std (2,)`` and ``cov (2, 2)`` in px, px and px^2; ``std`` is
        ``sqrt(diag(cov))``.
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if pts.shape[0] == 0:
        raise ValueError("location_stats needs at least one point")
    mean = pts.mean(axis=0)
    d = pts - mean
    cov = d.T @ d / pts.shape[0]  # (2, 2)
    return mean, np.sqrt(np.diag(cov)), cov


def _vec(a: np.ndarray) -> tuple[float, float]:
    return (float(a[0]), float(a[1]))


def object_goal(
    demos: Sequence[tuple[str, EndDetection, EndDetection]],
    relevance_px: float,
    min_std_px: float | None = None,
    episodes: Sequence[EpisodeRef | None] | None = None,
) -> ObjectGoal:
    """Statistics of one object over demonstrations.

    Args:
        demos: Per demonstration ``(video, first, last)``.
        relevance_px: Motion (px) from which the object counts as relevant.
        min_std_px: The reward's floor on goal standard deviations (px), the outlier test's
            smallest scale; None: no outlier test.
        episodes: Per demonstration, the LeRobot episode it is (None for a video file).

    Returns:
        The `ObjectGoal`: start over demos whose first frame found it, goal over demos whose
        last frame found it (outliers left out), motion over demos with both (outliers left
        out); notes on fallbacks, misses and outliers.
    """
    refs = list(episodes) if episodes is not None else [None] * len(demos)
    entries = [
        DemoEntry(video=v, first=f, last=la, lerobot=ref)
        for (v, f, la), ref in zip(demos, refs, strict=True)
    ]
    found_last = [i for i, e in enumerate(entries) if e.last.xy is not None]
    notes: list[str] = []
    if min_std_px is not None and found_last:
        pts = np.array([entries[i].last.xy for i in found_last])
        far = outliers(pts, min_std_px)
        median = np.median(pts, axis=0)
        for i, p, is_far in zip(found_last, pts, far, strict=True):
            # an object left where it was ends wherever that demo's layout put it: no goal
            # attempt, so no outlier
            first = entries[i].first.xy
            still = first is not None and float(np.hypot(*np.subtract(p, first))) < relevance_px
            if is_far and not still:
                entries[i] = dataclasses.replace(entries[i], outlier=True)
                notes.append(
                    f"{Path(entries[i].video).name}: last location {np.linalg.norm(p - median):.0f}"
                    " px from the median of the demos' last locations, left out of the goal"
                    " (a detection error?)"
                )
    kept = [e for e in entries if not e.outlier]
    starts = np.array([e.first.xy for e in entries if e.first.xy is not None]).reshape(-1, 2)
    ends = np.array([e.last.xy for e in kept if e.last.xy is not None]).reshape(-1, 2)
    both = [e for e in kept if e.first.xy is not None and e.last.xy is not None]

    for e in entries:
        for end in (e.first, e.last):
            if end.note is not None:
                notes.append(f"{Path(e.video).name}: {end.note}")

    start = goal = None
    if len(starts):
        mean, std, _ = location_stats(starts)
        start = StartStats(mean=_vec(mean), std=_vec(std))
    if len(ends):
        mean, std, cov = location_stats(ends)
        goal = GoalStats(
            mean=_vec(mean),
            std=_vec(std),
            cov=(_vec(cov[0]), _vec(cov[1])),
            three_sigma=_vec(3.0 * std),
        )
    boxes = [end.box for e in entries for end in (e.first, e.last) if end.box is not None]
    box_size = None
    if boxes:
        wh = np.array([[b[2] - b[0] + 1, b[3] - b[1] + 1] for b in boxes])  # (K, 2) px
        box_size = _vec(wh.mean(axis=0))
    motion = None
    if both:
        d = np.array([np.subtract(e.last.xy, e.first.xy) for e in both])  # (K, 2)
        motion = float(np.linalg.norm(d, axis=1).mean())
    if not len(starts) and not len(ends):
        notes.append("never detected in any demonstration: no location")
    elif motion is None:
        notes.append("no demonstration with both ends detected: motion unknown, not relevant")
    return ObjectGoal(
        relevant=motion is not None and motion >= relevance_px,
        motion_px=motion,
        start=start,
        goal=goal,
        demos=entries,
        notes=notes,
        box_size=box_size,
    )


def never_detected(goal: ObjectGoal) -> bool:
    """True when the object was not found at any end of any demonstration."""
    return goal.start is None and goal.goal is None


def motion_unknown(goal: ObjectGoal) -> bool:
    """True when no demonstration has the object at both ends (`never_detected` included):
    whether the demonstrations moved it cannot be told."""
    return goal.motion_px is None


@dataclass(frozen=True)
class DemoEnds:
    """The frames searched at both ends of one demonstration.

    Attributes:
        video: The demo's path as it is written in the spec.
        first_frames: ``(K, H, W, 3) uint8`` frames `first_indices`.
        first_indices: Frame indices from the first frame inward.
        last_frames: ``(K, H, W, 3) uint8`` frames `last_indices`.
        last_indices: Frame indices from the last frame inward.
        episode: The LeRobot episode this demo is; None for a video file.
    """

    video: str
    first_frames: np.ndarray
    first_indices: list[int]
    last_frames: np.ndarray
    last_indices: list[int]
    episode: EpisodeRef | None = None


def goal_spec(
    task: str,
    frame_size: FrameSize,
    relevance_px: float,
    demos: Sequence[DemoEnds],
    detectors: dict[str, Callable[[np.ndarray], Detections]],
    min_std_px: float | None = None,
) -> GoalSpec:
    """Detect every object at both ends of every demo and compute the goal spec (IV-B).

    Args:
        task: Task name.
        frame_size: Size of the demo frames.
        relevance_px: Motion threshold for relevance (px).
        demos: The end frames of each demonstration.
        detectors: Object name -> detect function (``(K, H, W, 3) uint8 -> Detections``).
        min_std_px: Smallest scale of the outlier test (px); default: the reward's floor on
            goal standard deviations, `lfd_nemo.reward.default_min_std`.
    """
    floor = default_min_std(frame_size) if min_std_px is None else float(min_std_px)
    objects: dict[str, ObjectGoal] = {}
    n = len(demos)
    for name, detect in detectors.items():
        # One batched call for every demo's first and last frame (a call costs far more than
        # a frame); the fallback windows are searched only where the object is not present.
        ends = detect(
            np.concatenate([d.first_frames[:1] for d in demos] + [d.last_frames[:1] for d in demos])
        )
        rows = []
        for i, d in enumerate(demos):
            first = locate_end(detect, d.first_frames, d.first_indices, "first", _take(ends, i))
            last = locate_end(detect, d.last_frames, d.last_indices, "last", _take(ends, n + i))
            rows.append((d.video, first, last))
        objects[name] = object_goal(rows, relevance_px, floor, [d.episode for d in demos])
        logger.debug("goal of %s: %s", name, objects[name])
    return GoalSpec(
        task=task,
        frame_size=frame_size,
        relevance_px=float(relevance_px),
        objects=choose_frames(objects, floor),
    )
