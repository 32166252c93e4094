"""Goal frames (issue 15): is a goal a place in the image, or a place next to another object?

For each relevant object the candidate frames are the image and every other object of the
task (the reference). In the image frame the goal is the spread of the object's last
locations, as in the paper; relative to reference ``r`` it is the spread of the offsets
``last(object) - last(r)`` over the same demonstrations (translation only: see
docs/specs.md, "Goal frames"). The frame kept is the one in which the demonstrations agree
most (Calinon's task-parameterised models apply the same principle).

The rule, per relevant object, with ``score(frame) = sqrt(det(floor_cov(cov, min_std_px)))``
(the floored generalised variance's square root, px^2: the 1-sigma ellipse's area over pi):

- a reference must be found (not an outlier's demo) in the last frame of *every* demo whose
  last location counts for the object's goal, and there must be at least
  `MIN_DEMOS_FOR_RELATION` of them;
- the reference frame with the smallest score wins if its score is at most
  ``score(image) / RELATION_MARGIN``; else the goal stays in the image frame.

The floor is the reward's (`min_std_px`): an image-frame goal that is already as tight as the
reward can use (``cow_top``: every std under the floor) cannot be beaten by any relation, so a
tight image goal never becomes relative by chance. The margin keeps a relation that is only a
little tighter than the image goal (chance, with few demos) in the image frame; its false-
relation rate on shuffled demos is measured by ``benchmarks/relation_controls.py``.

Chains and cycles are not formed: an object that is some other object's reference keeps the
image frame, and an object with a relative goal is nobody's reference. Objects are decided in
order of how much their best relation tightens their goal.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Mapping

import numpy as np

from lfd_nemo.reward import floor_cov
from lfd_nemo.spec import GoalStats, ObjectGoal

logger = logging.getLogger(__name__)

IMAGE = "image"  # the name of the image frame in `ObjectGoal.frame_scores`
RELATION_MARGIN = 4.0  # a relation must shrink the image-frame score by this factor
MIN_DEMOS_FOR_RELATION = 4  # fewer demos than this: the goal stays in the image frame
RELATION_NOTE = "goal relative to"  # how the note on a relative goal starts


def score(points: np.ndarray, min_std_px: float) -> float:
    """``sqrt(det(floor_cov(cov(points), min_std_px)))`` px^2 of ``(K, 2)`` px locations."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    d = pts - pts.mean(axis=0)
    cov = d.T @ d / len(pts)  # (2, 2) px^2, population estimate as in goals.location_stats
    return float(math.sqrt(max(np.linalg.det(floor_cov(cov, min_std_px)), 0.0)))


def goal_points(goal: ObjectGoal) -> list[int]:
    """Indices of the demos whose last location counts for the goal (found, not an outlier)."""
    return [i for i, e in enumerate(goal.demos) if e.last.xy is not None and not e.outlier]


def offsets(goal: ObjectGoal, reference: ObjectGoal) -> np.ndarray | None:
    """``(K, 2)`` px offsets ``last(object) - last(reference)`` over the object's goal demos.

    Returns:
        None when the reference was not found in the last frame of one of those demos (a
        relation must hold in every demo that defines the goal), or when the two objects'
        demo lists differ in length.
    """
    if len(goal.demos) != len(reference.demos):
        return None
    rows = []
    for i in goal_points(goal):
        ref = reference.demos[i].last.xy
        if ref is None:
            return None
        rows.append(np.subtract(goal.demos[i].last.xy, ref))
    return np.array(rows, dtype=np.float64).reshape(-1, 2)


def stats(points: np.ndarray) -> GoalStats:
    """Mean, std, covariance and 3-sigma of ``(K, 2)`` px points (population estimates)."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    mean = pts.mean(axis=0)
    d = pts - mean
    cov = d.T @ d / len(pts)
    std = np.sqrt(np.diag(cov))
    return GoalStats(
        mean=(float(mean[0]), float(mean[1])),
        std=(float(std[0]), float(std[1])),
        cov=((float(cov[0, 0]), float(cov[0, 1])), (float(cov[1, 0]), float(cov[1, 1]))),
        three_sigma=(float(3 * std[0]), float(3 * std[1])),
    )


def frame_scores(
    name: str, objects: Mapping[str, ObjectGoal], min_std_px: float
) -> dict[str, float]:
    """Score of every admissible frame of object `name`: ``"image"`` and each reference.

    A reference is admissible when `offsets` exist and there are at least
    `MIN_DEMOS_FOR_RELATION` of them.
    """
    goal = objects[name]
    pts = [goal.demos[i].last.xy for i in goal_points(goal)]
    out = {IMAGE: score(np.array(pts), min_std_px)}
    if len(pts) < MIN_DEMOS_FOR_RELATION:
        return out
    for ref, other in objects.items():
        if ref == name:
            continue
        off = offsets(goal, other)
        if off is not None:
            out[ref] = score(off, min_std_px)
    return out


def best_reference(scores: Mapping[str, float], allowed: set[str]) -> str | None:
    """The reference that wins by the margin among `allowed`, or None (the image frame)."""
    refs = [(s, r) for r, s in scores.items() if r != IMAGE and r in allowed]
    if not refs:
        return None
    s, ref = min(refs)
    return ref if s * RELATION_MARGIN <= scores[IMAGE] else None


def _undecided(goal: ObjectGoal) -> ObjectGoal:
    """The object without a frame decision (image frame, no scores, no relation note)."""
    notes = [t for t in goal.notes if not t.startswith(RELATION_NOTE)]
    return dataclasses.replace(
        goal, relative_to=None, relative_goal=None, frame_scores=None, notes=notes
    )


def choose_frames(objects: Mapping[str, ObjectGoal], min_std_px: float) -> dict[str, ObjectGoal]:
    """Each relevant object's goal frame, written into its `ObjectGoal` (see module doc).

    Args:
        objects: Every object of the task, as `goals.object_goal` made them.
        min_std_px: The reward's floor on goal standard deviations (px).

    Returns:
        The same objects in the same order; relevant ones gain ``frame_scores`` and, where a
        relation wins, ``relative_to`` and ``relative_goal`` (mean, std, cov, 3-sigma of the
        offsets to the reference) and a note.
    """
    objects = {n: _undecided(o) for n, o in objects.items()}  # a spec read back: decide anew
    relevant = [n for n, o in objects.items() if o.relevant and o.goal is not None]
    scores = {n: frame_scores(n, objects, min_std_px) for n in relevant}

    def gain(n: str) -> float:
        ref = best_reference(scores[n], set(objects))
        return 0.0 if ref is None else scores[n][IMAGE] / max(scores[n][ref], 1e-12)

    out = dict(objects)
    references: set[str] = set()
    relative: set[str] = set()
    for n in sorted(relevant, key=gain, reverse=True):
        ref = None
        if n not in references:
            ref = best_reference(scores[n], set(objects) - relative - {n})
        o = dataclasses.replace(objects[n], frame_scores=dict(scores[n]))
        if ref is not None:
            rel = stats(offsets(objects[n], objects[ref]))
            note = (
                f"{RELATION_NOTE} {ref}: the offsets to {ref} agree "
                f"{scores[n][IMAGE] / scores[n][ref]:.1f}x more tightly than the image locations"
            )
            o = dataclasses.replace(o, relative_to=ref, relative_goal=rel, notes=[*o.notes, note])
            references.add(ref)
            relative.add(n)
            logger.info("%s: %s", n, note)
        out[n] = o
    return out
