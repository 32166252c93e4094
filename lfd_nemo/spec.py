"""Goal and reward specs on disk: `GoalSpec` (goal.json) and `RewardSpec` (reward.json).

Both are plain frozen dataclasses with a schema version, `to_dict` / `from_dict` that
round-trip exactly (``GoalSpec.from_dict(s.to_dict()) == s``), validation that names the
offending field, and atomic writes (a temporary file in the same folder, then `os.replace`),
so an interrupted run never leaves a half-written spec. Field names and layout are the
contract of docs/design.md; every location is in pixels of the original demo frame (x = column,
y = row, origin at the centre of the top-left pixel).
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from lfd_nemo.errors import InputError
from lfd_nemo.fileio import refuse_special_input, write_text_atomic

GOAL_SCHEMA = "lfd-nemo/goal/1"
REWARD_SCHEMA = "lfd-nemo/reward/1"
MAX_FRAME_SIZE = 100_000  # px: the largest frame width or height of a spec (8K video is 7680)
# an object name, in a task file and in the specs: `fullmatch` (a `$` would let "cow\n" in)
NAME_PATTERN = re.compile(r"[a-z0-9_-]+")

Vec2 = tuple[float, float]
Mat2 = tuple[Vec2, Vec2]
Box = tuple[float, float, float, float]  # (x0, y0, x1, y1) px, inclusive outermost pixels


# --------------------------------------------------------------------------------------------
# validation helpers: one error type, messages that name the field


class _Reader:
    """Reads typed fields out of a JSON mapping, raising `InputError` that names the field."""

    def __init__(self, what: str) -> None:
        self.what = what

    def fail(self, key: str, expected: str, got: Any) -> InputError:
        return InputError(f"{self.what}: field '{key}' must be {expected}, got {got!r}")

    def mapping(self, d: Any, key: str) -> Mapping[str, Any]:
        if not isinstance(d, Mapping):
            raise self.fail(key, "an object", d)
        return d

    def get(self, d: Mapping[str, Any], key: str, path: str) -> Any:
        if key not in d:
            raise InputError(f"{self.what}: missing field '{path}{key}'")
        return d[key]

    def number(self, v: Any, key: str) -> float:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise self.fail(key, "a finite number", v)
        return float(v)

    def opt_number(self, v: Any, key: str) -> float | None:
        return None if v is None else self.number(v, key)

    def vec2(self, v: Any, key: str) -> Vec2:
        if not isinstance(v, (list, tuple)) or len(v) != 2:
            raise self.fail(key, "a list [x, y] of 2 numbers", v)
        return (self.number(v[0], key), self.number(v[1], key))

    def opt_vec2(self, v: Any, key: str) -> Vec2 | None:
        return None if v is None else self.vec2(v, key)

    def opt_box(self, v: Any, key: str) -> Box | None:
        if v is None:
            return None
        if not isinstance(v, (list, tuple)) or len(v) != 4:
            raise self.fail(key, "a list [x0, y0, x1, y1] of 4 numbers", v)
        x0, y0, x1, y1 = (self.number(c, key) for c in v)
        if x1 < x0 or y1 < y0:
            raise self.fail(key, "a box with x0 <= x1 and y0 <= y1", v)
        return (x0, y0, x1, y1)

    def mat2(self, v: Any, key: str) -> Mat2:
        if not isinstance(v, (list, tuple)) or len(v) != 2:
            raise self.fail(key, "a 2x2 list [[cxx, cxy], [cxy, cyy]]", v)
        return (self.vec2(v[0], key), self.vec2(v[1], key))

    def string(self, v: Any, key: str) -> str:
        if not isinstance(v, str):
            raise self.fail(key, "a string", v)
        return v

    def name(self, v: Any, key: str) -> str:
        """An object name, by the task file's rule (`NAME_PATTERN`)."""
        if not isinstance(v, str) or not NAME_PATTERN.fullmatch(v):
            raise self.fail(
                key,
                "an object name of lowercase letters, digits, '_' and '-' (as in the task file)",
                v,
            )
        return v

    def std2(self, v: Any, key: str) -> Vec2:
        """A pair of standard deviations: finite and >= 0."""
        out = self.vec2(v, key)
        if out[0] < 0 or out[1] < 0:
            raise self.fail(key, "standard deviations >= 0", list(out))
        return out

    def cov2(self, v: Any, key: str) -> Mat2:
        """A 2x2 covariance: symmetric and positive semi-definite (up to rounding), with a
        finite determinant (so the reward's floored covariance can be inverted)."""
        c = self.mat2(v, key)
        scale = abs(c[0][0]) + abs(c[1][1]) + 1.0
        det = c[0][0] * c[1][1] - c[0][1] * c[1][0]
        if (  # `not x >= y`, not `x < y`: a NaN (inf - inf) fails the check
            not (c[0][0] >= 0 and c[1][1] >= 0)
            or not abs(c[0][1] - c[1][0]) <= 1e-9 * scale
            or not math.isfinite(det)
            or not det >= -1e-9 * scale * scale
        ):
            raise self.fail(
                key,
                "a symmetric positive semi-definite 2x2 matrix with a finite determinant",
                [list(x) for x in c],
            )
        return c


def _invertible(c: Mat2) -> bool:
    """Whether `c` has a finite determinant > 0 and numpy inverts it to a finite matrix."""
    det = c[0][0] * c[1][1] - c[0][1] * c[1][0]
    if not (math.isfinite(det) and det > 0):
        return False
    import numpy as np  # here: reading a spec stays cheap for the CLI

    try:
        inv = np.linalg.inv(np.array(c, dtype=np.float64))
    except np.linalg.LinAlgError:
        return False
    return bool(np.isfinite(inv).all())


# What each of lfd-nemo's own schemas is, for a file given where another kind goes
_KINDS = {
    GOAL_SCHEMA: "a goal spec (goal.json)",
    REWARD_SCHEMA: "a reward spec (reward.json)",
    "lfd-nemo/detector/1": "a detector's metadata (DET.json)",
}


def _check_schema(r: _Reader, d: Mapping[str, Any], schema: str) -> None:
    got = d.get("schema")
    if got != schema and isinstance(got, str) and got in _KINDS:  # our file, the wrong kind
        raise InputError(
            f"{r.what}: it is {_KINDS[got]}, not {_KINDS[schema]}: give the file of that kind "
            f"(extract writes both specs into its output folder)"
        )
    if got != schema:
        raise InputError(
            f"{r.what}: schema is {got!r}, expected '{schema}': write it with this version of "
            f"lfd-nemo ('lfd-nemo extract')"
        )


def _list2(v: Vec2 | None) -> list[float] | None:
    return None if v is None else [v[0], v[1]]


# --------------------------------------------------------------------------------------------
# goal.json


@dataclass(frozen=True)
class FrameSize:
    """Size of the original demo frames in pixels."""

    width: int  # px
    height: int  # px

    def to_dict(self) -> dict[str, int]:
        return {"width": self.width, "height": self.height}

    @classmethod
    def from_dict(cls, d: Any, r: _Reader) -> FrameSize:
        d = r.mapping(d, "frame_size")
        w, h = r.get(d, "width", "frame_size."), r.get(d, "height", "frame_size.")
        for key, v in (("frame_size.width", w), ("frame_size.height", h)):
            if isinstance(v, bool) or not isinstance(v, int) or not 0 < v <= MAX_FRAME_SIZE:
                raise r.fail(key, f"a positive integer <= {MAX_FRAME_SIZE} (px)", v)
        return cls(w, h)


@dataclass(frozen=True)
class EndDetection:
    """Where one object was found at one end (first or last frame) of one demonstration.

    Attributes:
        xy: Location in original pixels, or None when the object was not found near that end.
        confidence: Detector confidence there (max pre-softmax activation), or None.
        frame: Index of the frame actually used (the first/last frame, or the nearest frame
            within the fallback window where the detector said the object is present); None
            when not found.
        note: Why another frame was used, or why there is no location; None when the end
            frame itself was used.
        box: The object's box ``(x0, y0, x1, y1)`` in original pixels (extension, issue 13:
            written when the detector has an extent head), or None.
    """

    xy: Vec2 | None
    confidence: float | None
    frame: int | None
    note: str | None = None
    box: Box | None = None

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {
            "xy": _list2(self.xy),
            "confidence": self.confidence,
            "frame": self.frame,
        }
        if self.box is not None:
            d["box"] = list(self.box)
        if self.note is not None:
            d["note"] = self.note
        return d

    @classmethod
    def from_dict(cls, d: Any, r: _Reader, key: str) -> EndDetection:
        d = r.mapping(d, key)
        frame = d.get("frame")
        if frame is not None and (isinstance(frame, bool) or not isinstance(frame, int)):
            raise r.fail(f"{key}.frame", "an integer or null", frame)
        note = d.get("note")
        if note is not None:
            r.string(note, f"{key}.note")
        return cls(
            xy=r.opt_vec2(r.get(d, "xy", f"{key}."), f"{key}.xy"),
            confidence=r.opt_number(d.get("confidence"), f"{key}.confidence"),
            frame=frame,
            note=note,
            box=r.opt_box(d.get("box"), f"{key}.box"),
        )


@dataclass(frozen=True)
class EpisodeRef:
    """Extension (issue 16): a demonstration that is an episode of a LeRobot dataset."""

    dataset: str  # the dataset root as written in the spec
    episode_index: int  # LeRobot's episode_index
    camera: str  # the video feature key whose frames were read

    def to_dict(self) -> dict[str, Any]:
        return {"dataset": self.dataset, "episode_index": self.episode_index, "camera": self.camera}

    @classmethod
    def from_dict(cls, d: Any, r: _Reader, key: str) -> EpisodeRef:
        d = r.mapping(d, key)
        index = r.get(d, "episode_index", f"{key}.")
        if isinstance(index, bool) or not isinstance(index, int) or index < 0:
            raise r.fail(f"{key}.episode_index", "an integer >= 0", index)
        return cls(
            dataset=r.string(r.get(d, "dataset", f"{key}."), f"{key}.dataset"),
            episode_index=index,
            camera=r.string(r.get(d, "camera", f"{key}."), f"{key}.camera"),
        )


@dataclass(frozen=True)
class DemoEntry:
    """One demonstration seen by one object's detector."""

    video: str  # the demo video's path as written in the spec (LeRobot: <dataset>/episode_N)
    first: EndDetection  # at (or near) the first frame
    last: EndDetection  # at (or near) the last frame
    # extension: the last location is far from every other demo's and is left out of the
    # goal statistics and the motion (written only when true)
    outlier: bool = False
    # extension (issue 16): the LeRobot dataset and episode this demo is (written when set)
    lerobot: EpisodeRef | None = None

    def to_dict(self) -> dict[str, Any]:
        d = {"video": self.video, "first": self.first.to_dict(), "last": self.last.to_dict()}
        if self.outlier:
            d["outlier"] = True
        if self.lerobot is not None:
            d["lerobot"] = self.lerobot.to_dict()
        return d

    @classmethod
    def from_dict(cls, d: Any, r: _Reader, key: str) -> DemoEntry:
        d = r.mapping(d, key)
        outlier = d.get("outlier", False)
        if not isinstance(outlier, bool):
            raise r.fail(f"{key}.outlier", "true or false", outlier)
        return cls(
            video=r.string(r.get(d, "video", f"{key}."), f"{key}.video"),
            first=EndDetection.from_dict(r.get(d, "first", f"{key}."), r, f"{key}.first"),
            last=EndDetection.from_dict(r.get(d, "last", f"{key}."), r, f"{key}.last"),
            outlier=outlier,
            lerobot=None
            if d.get("lerobot") is None
            else EpisodeRef.from_dict(d["lerobot"], r, f"{key}.lerobot"),
        )


@dataclass(frozen=True)
class StartStats:
    """Statistics of the first-frame locations over demonstrations (px)."""

    mean: Vec2  # px
    std: Vec2  # px, population standard deviation per axis

    def to_dict(self) -> dict[str, Any]:
        return {"mean": _list2(self.mean), "std": _list2(self.std)}

    @classmethod
    def from_dict(cls, d: Any, r: _Reader, key: str) -> StartStats:
        d = r.mapping(d, key)
        return cls(
            mean=r.vec2(r.get(d, "mean", f"{key}."), f"{key}.mean"),
            std=r.std2(r.get(d, "std", f"{key}."), f"{key}.std"),
        )


@dataclass(frozen=True)
class GoalStats:
    """Statistics of the last-frame locations over demonstrations (px): the goal (IV-B)."""

    mean: Vec2  # px
    std: Vec2  # px, population standard deviation per axis
    cov: Mat2  # px^2, population covariance [[cxx, cxy], [cxy, cyy]]
    three_sigma: Vec2  # px, 3 * std

    def to_dict(self) -> dict[str, Any]:
        return {
            "mean": _list2(self.mean),
            "std": _list2(self.std),
            "cov": [_list2(self.cov[0]), _list2(self.cov[1])],
            "three_sigma": _list2(self.three_sigma),
        }

    @classmethod
    def from_dict(cls, d: Any, r: _Reader, key: str) -> GoalStats:
        d = r.mapping(d, key)
        return cls(
            mean=r.vec2(r.get(d, "mean", f"{key}."), f"{key}.mean"),
            std=r.std2(r.get(d, "std", f"{key}."), f"{key}.std"),
            cov=r.cov2(r.get(d, "cov", f"{key}."), f"{key}.cov"),
            three_sigma=r.std2(r.get(d, "three_sigma", f"{key}."), f"{key}.three_sigma"),
        )


@dataclass(frozen=True)
class ObjectGoal:
    """One object of the task: relevance, motion, start and goal statistics, per-demo data.

    Attributes:
        relevant: ``motion_px >= relevance_px`` (False when the motion is unknown).
        motion_px: Mean over demonstrations of ``|last - first|`` in px (over the demos where
            both ends were found), or None when no demo has both.
        start: First-frame statistics, None when the object was never found at a start.
        goal: Last-frame statistics, None when the object was never found at an end.
        demos: One entry per demonstration, in task order.
        notes: Human-readable remarks (fallback frames used, never detected, a detector
            that failed its motion self-check).
        box_size: Mean ``(width, height)`` px of the object's boxes at the demos' ends
            (extension, issue 13: written when the detector reports boxes), or None.
        relative_to: The goal's frame (extension, issue 15): None for the image frame, else
            the reference object's name; written as ``"frame": "image"`` or
            ``"frame": {"relative_to": "cube"}``.
        relative_goal: With `relative_to`: statistics of the offsets ``last(object) -
            last(reference)`` over the demos (px); `goal` keeps the image-frame statistics.
        frame_scores: For a relevant object, the score of every admissible frame
            (``"image"`` and each reference; px^2, smaller is tighter; `lfd_nemo.frames`).
    """

    relevant: bool
    motion_px: float | None
    start: StartStats | None
    goal: GoalStats | None
    demos: list[DemoEntry]
    notes: list[str] = field(default_factory=list)
    box_size: Vec2 | None = None
    relative_to: str | None = None
    relative_goal: GoalStats | None = None
    frame_scores: dict[str, float] | None = None

    @property
    def frame_goal(self) -> GoalStats | None:
        """The goal in its own frame: `relative_goal` when relative, else `goal`."""
        return self.relative_goal if self.relative_to is not None else self.goal

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {
            "relevant": self.relevant,
            "motion_px": self.motion_px,
            "start": None if self.start is None else self.start.to_dict(),
            "goal": None if self.goal is None else self.goal.to_dict(),
            "frame": "image" if self.relative_to is None else {"relative_to": self.relative_to},
        }
        if self.relative_goal is not None:
            d["relative_goal"] = self.relative_goal.to_dict()
        if self.frame_scores is not None:
            d["frame_scores"] = dict(self.frame_scores)
        d["demos"] = [e.to_dict() for e in self.demos]
        if self.box_size is not None:
            d["box_size"] = {"mean": _list2(self.box_size)}
        if self.notes:
            d["notes"] = list(self.notes)
        return d

    @classmethod
    def from_dict(cls, d: Any, r: _Reader, key: str) -> ObjectGoal:
        d = r.mapping(d, key)
        relevant = r.get(d, "relevant", f"{key}.")
        if not isinstance(relevant, bool):
            raise r.fail(f"{key}.relevant", "true or false", relevant)
        start, goal = r.get(d, "start", f"{key}."), r.get(d, "goal", f"{key}.")
        demos = r.get(d, "demos", f"{key}.")
        if not isinstance(demos, list):
            raise r.fail(f"{key}.demos", "a list", demos)
        notes = d.get("notes", [])
        if not isinstance(notes, list):
            raise r.fail(f"{key}.notes", "a list of strings", notes)
        motion = r.opt_number(r.get(d, "motion_px", f"{key}."), f"{key}.motion_px")
        if motion is not None and motion < 0:
            raise r.fail(f"{key}.motion_px", "a distance >= 0 or null", motion)
        if relevant and (goal is None or motion is None):
            missing = "goal" if goal is None else "motion_px"
            raise InputError(
                f"{r.what}: field '{key}.relevant' is true but '{key}.{missing}' is null: a "
                f"relevant object needs a goal and a motion; regenerate the spec with "
                f"'lfd-nemo extract'"
            )
        box_size = d.get("box_size")
        if box_size is not None:
            box_size = r.vec2(
                r.get(r.mapping(box_size, f"{key}.box_size"), "mean", f"{key}.box_size."),
                f"{key}.box_size.mean",
            )
        relative_to = _read_frame(d.get("frame", "image"), r, f"{key}.frame")
        rel = d.get("relative_goal")
        if relative_to is not None and (rel is None or not relevant):
            why = (
                "the object is not relevant"
                if rel is not None
                else f"{key}.relative_goal is missing"
            )
            raise InputError(
                f"{r.what}: field '{key}.frame' is relative to '{relative_to}' but {why}: "
                f"regenerate the spec with 'lfd-nemo extract'"
            )
        scores = d.get("frame_scores")
        if scores is not None:
            scores = {
                r.name(k, f"{key}.frame_scores"): r.number(v, f"{key}.frame_scores.{k}")
                for k, v in r.mapping(scores, f"{key}.frame_scores").items()
            }
        return cls(
            relevant=relevant,
            motion_px=motion,
            start=None if start is None else StartStats.from_dict(start, r, f"{key}.start"),
            goal=None if goal is None else GoalStats.from_dict(goal, r, f"{key}.goal"),
            demos=[DemoEntry.from_dict(e, r, f"{key}.demos[{i}]") for i, e in enumerate(demos)],
            notes=[r.string(n, f"{key}.notes[{i}]") for i, n in enumerate(notes)],
            box_size=box_size,
            relative_to=relative_to,
            relative_goal=None
            if relative_to is None
            else GoalStats.from_dict(rel, r, f"{key}.relative_goal"),
            frame_scores=scores,
        )


def _read_frame(v: Any, r: _Reader, key: str) -> str | None:
    """``"image"`` -> None; ``{"relative_to": name}`` -> name."""
    if v == "image":
        return None
    if isinstance(v, Mapping) and set(v) == {"relative_to"} and isinstance(v["relative_to"], str):
        return r.name(v["relative_to"], f"{key}.relative_to")
    raise r.fail(key, '"image" or {"relative_to": "<object>"}', v)


@dataclass(frozen=True)
class GoalSpec:
    """The goal of a task for planners (goal.json, schema ``lfd-nemo/goal/1``).

    Attributes:
        task: Task name.
        frame_size: Size of the demo frames that every location refers to.
        relevance_px: Motion threshold used for `ObjectGoal.relevant` (px).
        objects: Every object of the task, relevant or not, in task order.
    """

    task: str
    frame_size: FrameSize
    relevance_px: float
    objects: dict[str, ObjectGoal]
    # extension: object -> fingerprint of the detector the spec was made with (written only
    # when known), so specs and detectors of two different runs are never mixed unnoticed
    detector_fingerprints: dict[str, str] = field(default_factory=dict)

    @property
    def relevant_objects(self) -> list[str]:
        """Names of the task-relevant objects, in task order."""
        return [k for k, o in self.objects.items() if o.relevant]

    def to_dict(self) -> dict[str, Any]:
        return {
            "schema": GOAL_SCHEMA,
            "task": self.task,
            "frame_size": self.frame_size.to_dict(),
            "relevance_px": self.relevance_px,
            "objects": {k: o.to_dict() for k, o in self.objects.items()},
            **_fingerprints_dict(self.detector_fingerprints),
        }

    @classmethod
    def from_dict(cls, d: Any, what: str = "goal spec") -> GoalSpec:
        r = _Reader(what)
        d = r.mapping(d, "<top level>")
        _check_schema(r, d, GOAL_SCHEMA)
        objects = r.mapping(r.get(d, "objects", ""), "objects")
        parsed = {
            r.name(k, "objects"): ObjectGoal.from_dict(v, r, f"objects.{k}")
            for k, v in objects.items()
        }
        for k, o in parsed.items():
            ref = o.relative_to
            if ref is not None and (ref == k or ref not in parsed or parsed[ref].goal is None):
                raise InputError(
                    f"{what}: field 'objects.{k}.frame' is relative to {ref!r}, which is "
                    f"{'the object itself' if ref == k else 'not an object with a goal'}: "
                    f'name another object of the task or "image"'
                )
        return cls(
            task=r.string(r.get(d, "task", ""), "task"),
            frame_size=FrameSize.from_dict(r.get(d, "frame_size", ""), r),
            relevance_px=r.number(r.get(d, "relevance_px", ""), "relevance_px"),
            objects=parsed,
            detector_fingerprints=_read_fingerprints(d, r),
        )

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2, allow_nan=False) + "\n"

    @classmethod
    def from_json(cls, text: str, what: str = "goal spec") -> GoalSpec:
        return cls.from_dict(_parse_json(text, what), what)

    def save(self, path: str | Path) -> None:
        """Write goal.json atomically."""
        write_text_atomic(path, self.to_json())

    @classmethod
    def load(cls, path: str | Path) -> GoalSpec:
        """Read and validate goal.json.

        Raises:
            InputError: Missing file, invalid JSON, wrong schema or a malformed field.
        """
        return cls.from_json(_read(path, "goal spec"), f"goal spec '{path}'")


# --------------------------------------------------------------------------------------------
# reward.json

REWARD_FORMULA = (
    "reward = sum_i w_i r_i / sum_i w_i over the relevant objects i; r_i = exp(-d_i^2 / 18) "
    "with d_i^2 = (p_i - mean_i)^T cov_i^-1 (p_i - mean_i) the squared Mahalanobis distance of "
    "the detected location p_i (px) under the term's covariance (the goal covariance with its "
    "standard deviations floored at min_std_px); r_i = 0 when object i is not detected. "
    "r_i is 1 at the goal mean and exp(-1/2) = 0.61 on the 3-sigma ellipse. A term with "
    "relative_to scores the offset p_i - p_ref of object i from its reference, detected in the "
    "same image, and is 0 when either is not detected."
)
SUCCESS_RULE = (
    "every relevant object (and its reference, for a relative term) is detected and inside its "
    "sigma-ellipse (d_i <= sigma)"
)


@dataclass(frozen=True)
class RewardTerm:
    """One relevant object's term of the reward.

    Attributes:
        object: Object name (a key of `RewardSpec.detectors`).
        mean: Goal mean (px).
        cov: Covariance (px^2) that the reward and success use: the goal covariance of the
            demonstrations with every standard deviation floored at `RewardSpec.min_std_px`.
        weight: Weight of the term in the normalised sum (> 0).
        relative_to: The reference object (extension, issue 15): `mean` and `cov` are then
            of the offset ``p_object - p_reference`` (px), both detected in the same image;
            None: of the image location (written only when set).
    """

    object: str
    mean: Vec2
    cov: Mat2
    weight: float = 1.0
    relative_to: str | None = None

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {
            "object": self.object,
            "mean": _list2(self.mean),
            "cov": [_list2(self.cov[0]), _list2(self.cov[1])],
            "weight": self.weight,
        }
        if self.relative_to is not None:
            d["relative_to"] = self.relative_to
        return d

    @classmethod
    def from_dict(cls, d: Any, r: _Reader, key: str) -> RewardTerm:
        d = r.mapping(d, key)
        weight = r.number(d.get("weight", 1.0), f"{key}.weight")
        if not weight > 0:
            raise r.fail(f"{key}.weight", "> 0", weight)
        cov = r.mat2(r.get(d, "cov", f"{key}."), f"{key}.cov")
        if not (cov[0][0] > 0 and cov[1][1] > 0) or cov[0][1] != cov[1][0] or not _invertible(cov):
            raise r.fail(
                f"{key}.cov",
                "symmetric positive definite with a finite determinant and inverse",
                [list(c) for c in cov],
            )
        ref = d.get("relative_to")
        return cls(
            object=r.name(r.get(d, "object", f"{key}."), f"{key}.object"),
            mean=r.vec2(r.get(d, "mean", f"{key}."), f"{key}.mean"),
            cov=cov,
            weight=weight,
            relative_to=None if ref is None else r.name(ref, f"{key}.relative_to"),
        )


@dataclass(frozen=True)
class RewardSpec:
    """The learned reward of a task (reward.json, schema ``lfd-nemo/reward/1``).

    Attributes:
        task: Task name.
        frame_size: Size of the demo frames that the goal means refer to; images of another
            size are mapped to it.
        detectors: Object name -> detector checkpoint (``.pt``), relative to the spec's folder.
        terms: One term per relevant object.
        min_std_px: Floor on every goal standard deviation (px), so a tight goal still gives
            a gradient.
        sigma: Success radius in standard deviations (3: the 3-sigma ellipse).
        formula: The reward formula in words (documentation for readers of the file).
        success_rule: The success rule in words.
    """

    task: str
    frame_size: FrameSize
    detectors: dict[str, str]
    terms: list[RewardTerm]
    min_std_px: float
    sigma: float = 3.0
    formula: str = REWARD_FORMULA
    success_rule: str = SUCCESS_RULE
    # extension: object -> fingerprint of its detector when the spec was made (see GoalSpec)
    detector_fingerprints: dict[str, str] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {
            "schema": REWARD_SCHEMA,
            "task": self.task,
            "frame_size": self.frame_size.to_dict(),
            "detectors": dict(self.detectors),
            "terms": [t.to_dict() for t in self.terms],
            "min_std_px": self.min_std_px,
            "reward": self.formula,
            "success": {"rule": self.success_rule, "sigma": self.sigma},
            **_fingerprints_dict(self.detector_fingerprints),
        }

    @classmethod
    def from_dict(cls, d: Any, what: str = "reward spec") -> RewardSpec:
        r = _Reader(what)
        d = r.mapping(d, "<top level>")
        _check_schema(r, d, REWARD_SCHEMA)
        detectors = r.mapping(r.get(d, "detectors", ""), "detectors")
        terms_raw = r.get(d, "terms", "")
        if not isinstance(terms_raw, list):
            raise r.fail("terms", "a list", terms_raw)
        terms = [RewardTerm.from_dict(t, r, f"terms[{i}]") for i, t in enumerate(terms_raw)]
        weight_sum = sum(t.weight for t in terms)  # as the reward adds them
        if not math.isfinite(weight_sum):
            raise InputError(
                f"{what}: fields 'terms[*].weight' sum to {weight_sum!r}, too large for the "
                f"reward's normalisation: use smaller weights (only their ratios matter)"
            )
        seen: dict[str, int] = {}
        for i, t in enumerate(terms):
            if t.object not in detectors:
                raise InputError(
                    f"{what}: terms[{i}] is for object '{t.object}' but 'detectors' has no entry "
                    f"for it: add its detector path"
                )
            if t.object in seen:
                raise InputError(
                    f"{what}: terms[{i}] repeats object '{t.object}' of terms[{seen[t.object]}] "
                    f"(the reward would count it twice): keep one term per object"
                )
            seen[t.object] = i
            if t.relative_to is not None and (
                t.relative_to == t.object or t.relative_to not in detectors
            ):
                raise InputError(
                    f"{what}: terms[{i}].relative_to is {t.relative_to!r} but "
                    + (
                        "that is the term's own object: name another object"
                        if t.relative_to == t.object
                        else "'detectors' has no entry for it: add its detector path"
                    )
                )
        for k, v in detectors.items():
            r.name(k, "detectors")
            if not isinstance(v, str) or not v.strip() or Path(v).suffix != ".pt":
                raise r.fail(f"detectors.{k}", "the path of a detector's .pt file", v)
        success = r.mapping(d.get("success", {}), "success")
        sigma = r.number(success.get("sigma", 3.0), "success.sigma")
        min_std = r.number(r.get(d, "min_std_px", ""), "min_std_px")
        if sigma <= 0:
            raise r.fail("success.sigma", "> 0", sigma)
        if min_std < 0:
            raise r.fail("min_std_px", ">= 0", min_std)
        return cls(
            task=r.string(r.get(d, "task", ""), "task"),
            frame_size=FrameSize.from_dict(r.get(d, "frame_size", ""), r),
            detectors={
                r.string(k, "detectors"): r.string(v, f"detectors.{k}")
                for k, v in detectors.items()
            },
            terms=terms,
            min_std_px=min_std,
            sigma=sigma,
            formula=r.string(d.get("reward", REWARD_FORMULA), "reward"),
            success_rule=r.string(success.get("rule", SUCCESS_RULE), "success.rule"),
            detector_fingerprints=_read_fingerprints(d, r),
        )

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2, allow_nan=False) + "\n"

    @classmethod
    def from_json(cls, text: str, what: str = "reward spec") -> RewardSpec:
        return cls.from_dict(_parse_json(text, what), what)

    def save(self, path: str | Path) -> None:
        """Write reward.json atomically."""
        write_text_atomic(path, self.to_json())

    @classmethod
    def load(cls, path: str | Path) -> RewardSpec:
        """Read and validate reward.json.

        Raises:
            InputError: Missing file, invalid JSON, wrong schema or a malformed field.
        """
        return cls.from_json(_read(path, "reward spec"), f"reward spec '{path}'")


def _fingerprints_dict(fps: Mapping[str, str]) -> dict[str, Any]:
    return {"detector_fingerprints": dict(fps)} if fps else {}


def _read_fingerprints(d: Mapping[str, Any], r: _Reader) -> dict[str, str]:
    raw = r.mapping(d.get("detector_fingerprints", {}), "detector_fingerprints")
    return {
        r.string(k, "detector_fingerprints"): r.string(v, f"detector_fingerprints.{k}")
        for k, v in raw.items()
    }


def _read(path: str | Path, what: str) -> str:
    p = Path(path)
    other = {".pt": "a detector's weights", ".onnx": "an exported ONNX graph"}
    if p.suffix.lower() in other:  # a mix-up of arguments, not a broken spec to regenerate
        file = "reward.json" if what == "reward spec" else "goal.json"
        raise InputError(
            f"'{p}' is {other[p.suffix.lower()]}, not a {what}: give the {file} that "
            f"'lfd-nemo extract' wrote (out/<task>/{file})"
        )
    refuse_special_input(p, what)
    if not p.is_file():
        raise InputError(f"{what} '{p}' not found: run 'lfd-nemo extract TASK.yaml' first")
    try:
        data = p.read_bytes()
    except OSError as err:
        raise InputError(f"{what} '{p}' cannot be read: {err.strerror or err}") from None
    try:
        return data.decode("utf-8-sig")  # a byte-order mark (Windows editors write one) is not text
    except UnicodeDecodeError:
        raise InputError(
            f"{what} '{p}' is not UTF-8 text (binary, or saved as UTF-16?): regenerate it with "
            f"'lfd-nemo extract' or save it as UTF-8"
        ) from None


def _no_duplicate_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in pairs:
        if k in out:
            raise _DuplicateKey(k)
        out[k] = v
    return out


class _DuplicateKey(ValueError):
    pass


def _parse_json(text: str, what: str) -> Any:
    """Parse a spec's JSON; a key given twice in one object is an error, not a silent pick."""
    try:
        return json.loads(text, object_pairs_hook=_no_duplicate_keys)
    except _DuplicateKey as err:
        raise InputError(
            f"{what}: key '{err}' appears twice in one JSON object: keep one"
        ) from None
    except json.JSONDecodeError as err:
        raise InputError(
            f"{what} is not valid JSON ({err}): regenerate it with 'lfd-nemo extract'"
        ) from None
    except RecursionError:
        raise InputError(
            f"{what} is nested too deeply to be a spec: regenerate it with 'lfd-nemo extract'"
        ) from None
