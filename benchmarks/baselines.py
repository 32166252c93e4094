"""The paper's baselines (section IV-D): template matching and OpenCV trackers.

Both families get extra supervision that NEMO never sees: the object's true bounding box in
the first test frame where it is visible (its *init frame*), and its true position there.
Template matching cuts the template at that box and searches every frame for it; a tracker
is initialised with that box and updated frame by frame from there on.

A baseline reports a box per frame; its position estimate is the box centre shifted by the
offset between the true position and the box centre in the init frame, so that a baseline
that finds the box exactly scores zero error even when the ground-truth point (a projected
body centre) is not the centre of its box.

This module needs only numpy and OpenCV (no torch, no lfd_nemo internals), so it can run
under a separate interpreter that has ``opencv-contrib-python-headless`` installed, which
adds KCF, CSRT, MOSSE, MedianFlow, TLD and Boosting (see ``benchmarks/README.md``)::

    python -m benchmarks.baselines VIDEO GT.json -o predictions.json
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

logger = logging.getLogger(__name__)

GT_SCHEMA = "lfd-nemo/ground-truth/1"
PREDICTIONS_SCHEMA = "lfd-nemo/bench-baselines/1"

#: The four scores of the paper (Lewis 1995): name -> (OpenCV method, best is the minimum).
TEMPLATE_METHODS: dict[str, tuple[int, bool]] = {
    "TM_CCORR": (cv2.TM_CCORR, False),
    "TM_CCORR_NORMED": (cv2.TM_CCORR_NORMED, False),
    "TM_CCOEFF_NORMED": (cv2.TM_CCOEFF_NORMED, False),
    "TM_SQDIFF": (cv2.TM_SQDIFF, True),
}

#: Trackers that need network weights we do not ship (skipped with this note).
_DNN_TRACKERS = {
    "DaSiamRPN": "needs dasiamrpn_model.onnx weights (not shipped)",
    "Nano": "needs NanoTrack backbone/head .onnx weights (not shipped)",
    "Vit": "needs vitTracker.onnx weights (not shipped)",
}

#: Classic trackers: name -> candidate factories, first found wins ("legacy." = cv2.legacy).
_TRACKER_FACTORIES: dict[str, tuple[str, ...]] = {
    "MIL": ("TrackerMIL_create",),
    "KCF": ("TrackerKCF_create", "legacy.TrackerKCF_create"),
    "CSRT": ("TrackerCSRT_create", "legacy.TrackerCSRT_create"),
    "MOSSE": ("legacy.TrackerMOSSE_create",),
    "MedianFlow": ("legacy.TrackerMedianFlow_create",),
    "TLD": ("legacy.TrackerTLD_create",),
    "Boosting": ("legacy.TrackerBoosting_create",),  # the paper's OLB (online boosting)
}

#: Smallest template / tracker box side in pixels (tiny boxes make matchTemplate degenerate).
MIN_BOX_SIDE = 4

#: The init frame is the first frame where at least this fraction of the object is visible
#: (a box around a half-occluded object would handicap the baselines), else the first
#: visible frame.
INIT_MIN_FRACTION = 0.8


@dataclass(frozen=True)
class BaselineSpec:
    """One baseline method.

    Attributes:
        name: e.g. ``"TM_SQDIFF"`` or ``"MIL"``.
        kind: ``"template"`` or ``"tracker"``.
        factory: for trackers, a zero-argument callable returning a fresh OpenCV tracker.
    """

    name: str
    kind: str
    factory: Callable[[], object] | None = None


@dataclass(frozen=True)
class ObjectTruth:
    """Ground truth of one object in one video (the demo world's format, architecture.md).

    Attributes:
        xy: (N, 2) float64 true position per frame, original pixels (x = column, y = row);
            NaN where unknown.
        visible: (N,) bool, the object is visible in the frame.
        box: (N, 4) float64 ``[x0, y0, x1, y1]`` inclusive pixel bounds of the object's
            segmentation; NaN where there is none.
        fraction: (N,) float64 visible fraction of the object (1 where the file has none).
    """

    xy: np.ndarray
    visible: np.ndarray
    box: np.ndarray
    fraction: np.ndarray | None = None

    def visible_fraction(self) -> np.ndarray:
        """(N,) float64: `fraction`, or ones when the ground truth has none."""
        return np.ones(len(self.visible)) if self.fraction is None else self.fraction


@dataclass(frozen=True)
class GroundTruth:
    """Ground truth of a video: frame size and one `ObjectTruth` per object.

    Attributes:
        width: frame width in pixels.
        height: frame height in pixels.
        num_frames: frames in the video.
        objects: object name -> its ground truth.
        segments: ``[start, end)`` frame ranges evaluated separately (a baseline is
            re-initialised in each); the whole video when the file has none.
        train_frames: (K,) int frame indices that a learner may train on (real clip only;
            empty for the demo world, where NEMO trains on other videos).
    """

    width: int
    height: int
    num_frames: int
    objects: dict[str, ObjectTruth]
    segments: list[tuple[int, int]] = field(default_factory=list)
    train_frames: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))

    @property
    def diagonal(self) -> float:
        """Image diagonal in pixels, the unit of the error metric."""
        return math.hypot(self.width, self.height)


def _as_float_array(rows: Sequence[Sequence[float] | None], width: int) -> np.ndarray:
    out = np.full((len(rows), width), np.nan)
    for i, row in enumerate(rows):
        if row is not None:
            out[i] = [np.nan if v is None else float(v) for v in row]
    return out


def load_ground_truth(path: str | Path) -> GroundTruth:
    """Read a ground-truth JSON (schema ``lfd-nemo/ground-truth/1``).

    Raises:
        lfd_nemo.errors.InputError: missing file, wrong schema or inconsistent lengths.
    """
    from lfd_nemo.errors import InputError

    path = Path(path)
    if not path.is_file():
        raise InputError(f"ground truth '{path}' not found: render the demos first")
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise InputError(f"ground truth '{path}' is not valid JSON: {err}") from err
    if data.get("schema") != GT_SCHEMA:
        raise InputError(
            f"ground truth '{path}' has schema {data.get('schema')!r}, expected {GT_SCHEMA!r}"
        )
    n = int(data["num_frames"])
    objects = {}
    for name, obj in data["objects"].items():
        truth = ObjectTruth(
            xy=_as_float_array(obj["xy"], 2),
            visible=np.asarray(obj["visible"], dtype=bool),
            box=_as_float_array(obj.get("box") or [None] * n, 4),
            fraction=np.array(
                [1.0 if v is None else float(v) for v in obj.get("visible_fraction") or [1.0] * n]
            ),
        )
        if not (len(truth.xy) == len(truth.visible) == len(truth.box) == len(truth.fraction) == n):
            raise InputError(
                f"ground truth '{path}': object {name!r} does not have "
                f"num_frames={n} entries in xy/visible/box"
            )
        objects[name] = truth
    segments = [tuple(s) for s in data.get("segments") or [(0, n)]]
    train = np.asarray(data.get("train_frames") or [], dtype=np.int64)
    return GroundTruth(
        width=int(data["frame_size"]["width"]),
        height=int(data["frame_size"]["height"]),
        num_frames=n,
        objects=objects,
        segments=segments,
        train_frames=train,
    )


def _resolve_factory(path: str) -> Callable[[], object] | None:
    module: object = cv2
    *parents, leaf = path.split(".")
    for part in parents:
        module = getattr(module, part, None)
        if module is None:
            return None
    return getattr(module, leaf, None)


def available_baselines() -> tuple[list[BaselineSpec], dict[str, str]]:
    """Every baseline this OpenCV build can run, and the ones it cannot with the reason.

    Returns:
        ``(specs, skipped)``: the runnable baselines (template matching first), and
        name -> why it was skipped (absent from this build, or needs weights we lack).
    """
    specs = [BaselineSpec(name, "template") for name in TEMPLATE_METHODS]
    skipped: dict[str, str] = {}
    for name, candidates in _TRACKER_FACTORIES.items():
        factory = next((f for c in candidates if (f := _resolve_factory(c)) is not None), None)
        if factory is None:
            skipped[name] = (
                "not in this OpenCV build (install opencv-contrib-python-headless, "
                "see benchmarks/README.md)"
            )
        else:
            specs.append(BaselineSpec(name, "tracker", factory))
    skipped.update(_DNN_TRACKERS)
    return specs, skipped


def box_to_rect(box: np.ndarray, width: int, height: int) -> tuple[int, int, int, int]:
    """Inclusive ``[x0, y0, x1, y1]`` -> OpenCV rect ``(x, y, w, h)``, at least MIN_BOX_SIDE.

    The rect is grown symmetrically to the minimum side and clipped to the frame.
    """
    x0, y0, x1, y1 = (float(v) for v in box)
    rect = []
    for lo, hi, size in ((x0, x1, width), (y0, y1, height)):
        lo, hi = int(math.floor(lo)), int(math.ceil(hi)) + 1  # half-open [lo, hi)
        grow = max(0, MIN_BOX_SIDE - (hi - lo))
        lo, hi = lo - grow // 2, hi + (grow - grow // 2)
        lo, hi = max(0, lo), min(size, hi)
        if hi - lo < MIN_BOX_SIDE:  # at the border: extend inwards
            lo, hi = (0, MIN_BOX_SIDE) if lo == 0 else (size - MIN_BOX_SIDE, size)
        rect.append((lo, hi - lo))
    (x, w), (y, h) = rect
    return x, y, w, h


def _rect_centre(rect: Sequence[float]) -> np.ndarray:
    x, y, w, h = (float(v) for v in rect)
    return np.array([x + (w - 1) / 2, y + (h - 1) / 2])  # pixel-centre convention


def template_match(
    frames: np.ndarray, init_frame: int, rect: tuple[int, int, int, int], method: str
) -> np.ndarray:
    """Best match of the template cut at ``rect`` in frame ``init_frame``, in every frame.

    Args:
        frames: (N, H, W, 3) uint8 RGB.
        init_frame: frame the template is cut from.
        rect: ``(x, y, w, h)`` template rect in pixels.
        method: a key of `TEMPLATE_METHODS`.

    Returns:
        (N, 2) float64 centre of the best-matching window per frame, pixels.
    """
    cv_method, best_is_min = TEMPLATE_METHODS[method]
    x, y, w, h = rect
    template = np.ascontiguousarray(frames[init_frame, y : y + h, x : x + w])
    out = np.empty((len(frames), 2))
    for t, frame in enumerate(frames):
        scores = cv2.matchTemplate(frame, template, cv_method)
        lo_val, hi_val, lo_loc, hi_loc = cv2.minMaxLoc(scores)
        bx, by = lo_loc if best_is_min else hi_loc
        out[t] = _rect_centre((bx, by, w, h))
    return out


def track(
    frames: np.ndarray,
    init_frame: int,
    rect: tuple[int, int, int, int],
    factory: Callable[[], object],
) -> tuple[np.ndarray, np.ndarray]:
    """Run an OpenCV tracker from ``init_frame`` to the end.

    A frame where the tracker reports failure (or raises) keeps the last known centre: a
    tracker has no other estimate to give, and holding is what a user of it would do.

    Args:
        frames: (N, H, W, 3) uint8 RGB.
        init_frame: frame the tracker is initialised in with ``rect``.
        rect: ``(x, y, w, h)`` pixels.
        factory: returns a fresh tracker (``cv2.TrackerMIL_create`` ...).

    Returns:
        ``(xy, ok)``: (N, 2) float64 box centre per frame (NaN before ``init_frame``) and
        (N,) bool, the tracker reported success (True in the init frame).
    """
    xy = np.full((len(frames), 2), np.nan)
    ok = np.zeros(len(frames), dtype=bool)
    tracker = factory()
    tracker.init(cv2.cvtColor(frames[init_frame], cv2.COLOR_RGB2BGR), rect)
    last = _rect_centre(rect)
    xy[init_frame], ok[init_frame] = last, True
    for t in range(init_frame + 1, len(frames)):
        try:
            found, box = tracker.update(cv2.cvtColor(frames[t], cv2.COLOR_RGB2BGR))
        except cv2.error:
            found, box = False, None
        if found and box is not None and box[2] > 0 and box[3] > 0:
            last = _rect_centre(box)
        xy[t], ok[t] = last, bool(found)
    return xy, ok


def first_visible_frame(
    truth: ObjectTruth, start: int = 0, end: int | None = None, min_fraction: float = 0.0
) -> int | None:
    """First frame in ``[start, end)`` where the object is visible, has a box and a position,
    and at least ``min_fraction`` of it is visible."""
    end = len(truth.visible) if end is None else end
    frac = truth.visible_fraction()
    for t in range(start, end):
        if (
            truth.visible[t]
            and frac[t] >= min_fraction
            and np.isfinite(truth.box[t]).all()
            and np.isfinite(truth.xy[t]).all()
        ):
            return t
    return None


def init_frame(truth: ObjectTruth, start: int = 0, end: int | None = None) -> int | None:
    """The baselines' init frame in ``[start, end)``: the first mostly visible frame
    (`INIT_MIN_FRACTION`), else the first visible one; None if the object never shows."""
    t = first_visible_frame(truth, start, end, INIT_MIN_FRACTION)
    return first_visible_frame(truth, start, end) if t is None else t


def run_baseline(
    spec: BaselineSpec,
    segment_frames: Sequence[np.ndarray],
    truth: ObjectTruth,
    segments: Sequence[tuple[int, int]],
) -> tuple[np.ndarray, list[int]]:
    """Position estimates of one baseline for one object, re-initialised in each segment.

    Args:
        spec: the baseline.
        segment_frames: per segment, its (n_i, H, W, 3) uint8 RGB frames.
        truth: the object's ground truth over the whole video (gives the init box and the
            init position).
        segments: ``[start, end)`` frame ranges of ``segment_frames``; in each, the baseline
            is initialised at its `init_frame`.

    Returns:
        ``(xy, init_frames)``: (N, 2) float64 pixels for the whole video (NaN where the
        baseline has no estimate: outside the segments, and before a tracker's init frame),
        and the init frame of each segment that had one.
    """
    xy = np.full((len(truth.visible), 2), np.nan)
    inits = []
    for (start, end), seg in zip(segments, segment_frames, strict=True):
        t0 = init_frame(truth, start, end)
        if t0 is None:
            continue
        inits.append(t0)
        height, width = seg.shape[1:3]
        rect = box_to_rect(truth.box[t0], width, height)
        offset = truth.xy[t0] - _rect_centre(rect)
        if spec.kind == "template":
            est = template_match(seg, t0 - start, rect, spec.name)
        else:
            assert spec.factory is not None
            est, _ = track(seg, t0 - start, rect, spec.factory)
        xy[start:end] = est + offset
    return xy, inits


def read_segments(path: str | Path, segments: Sequence[tuple[int, int]]) -> list[np.ndarray]:
    """Decode a video once, keeping only the frames of the given segments.

    Args:
        path: video file.
        segments: ``[start, end)`` frame ranges (may overlap).

    Returns:
        Per segment, (n_i, H, W, 3) uint8 RGB frames (fewer than ``end - start`` if the video
        is shorter).

    Raises:
        lfd_nemo.errors.InputError: missing or undecodable file.
    """
    from lfd_nemo.errors import InputError

    path = Path(path)
    if not path.is_file():
        raise InputError(f"video '{path}' not found: render the demos first")
    cap = cv2.VideoCapture(str(path))
    kept: list[list[np.ndarray]] = [[] for _ in segments]
    last = max((b for _, b in segments), default=0)
    t = 0
    while t < last:
        ok, frame = cap.read()
        if not ok:
            break
        rgb = None
        for i, (a, b) in enumerate(segments):
            if a <= t < b:
                rgb = cv2.cvtColor(frame, cv2.COLOR_BGR2RGB) if rgb is None else rgb
                kept[i].append(rgb)
        t += 1
    cap.release()
    if t == 0:
        raise InputError(f"video '{path}' could not be decoded: re-render or re-encode it")
    return [np.stack(k) if k else np.zeros((0, 1, 1, 3), np.uint8) for k in kept]


def run_all_baselines(
    video: str | Path,
    gt: str | Path,
    methods: Sequence[str] | None = None,
    objects: Sequence[str] | None = None,
) -> dict:
    """Every available baseline on every object of a test video (a JSON-able dict).

    Args:
        video: the test video.
        gt: its ground-truth JSON (its ``segments``, when present, are the ranges that are
            evaluated, each with its own init frame).
        methods: restrict to these baseline names (default: all available).
        objects: restrict to these objects (default: all in the ground truth).

    Returns:
        ``{"schema", "video", "opencv", "skipped": {name: why},
        "methods": {name: {"kind", "seconds", "objects": {obj: {"xy": [[x, y] | null ...],
        "init_frames": [...]}}}}}``.
    """
    truth = load_ground_truth(gt)
    segment_frames = read_segments(video, truth.segments)
    segments = [(a, a + len(f)) for (a, _), f in zip(truth.segments, segment_frames, strict=True)]
    specs, skipped = available_baselines()
    if methods is not None:
        specs = [s for s in specs if s.name in set(methods)]
    names = list(truth.objects) if objects is None else list(objects)
    result: dict = {
        "schema": PREDICTIONS_SCHEMA,
        "video": str(video),
        "opencv": cv2.__version__,
        "skipped": skipped,
        "methods": {},
    }
    for spec in specs:
        per_obj = {}
        start_time = time.perf_counter()
        for name in names:
            xy, inits = run_baseline(spec, segment_frames, truth.objects[name], segments)
            per_obj[name] = {
                "xy": [
                    None if not np.isfinite(p).all() else [round(float(v), 3) for v in p]
                    for p in xy
                ],
                "init_frames": inits,
            }
        seconds = time.perf_counter() - start_time
        logger.info("baseline %s on %s: %.1f s", spec.name, Path(video).name, seconds)
        result["methods"][spec.name] = {"kind": spec.kind, "seconds": seconds, "objects": per_obj}
    return result


def predictions_xy(pred: dict, method: str, obj: str) -> np.ndarray:
    """(N, 2) float64 positions of ``method`` for ``obj`` from `run_all_baselines`' dict."""
    rows = pred["methods"][method]["objects"][obj]["xy"]
    return _as_float_array(rows, 2)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m benchmarks.baselines VIDEO GT.json -o OUT.json``: run every baseline."""
    from lfd_nemo.errors import InputError

    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.baselines",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("video", type=Path, nargs="?")
    parser.add_argument("gt", type=Path, nargs="?", metavar="GT.json")
    parser.add_argument("-o", "--output", type=Path)
    parser.add_argument("--methods", nargs="*", help="baseline names (default: all available)")
    parser.add_argument("--objects", nargs="*", help="object names (default: all)")
    parser.add_argument("--list", action="store_true", help="list baselines and exit")
    parser.add_argument("--threads", type=int, help="OpenCV threads (default: OpenCV's choice)")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s", stream=sys.stderr)
    if args.threads:
        cv2.setNumThreads(args.threads)
    if args.list:
        specs, skipped = available_baselines()
        for s in specs:
            sys.stdout.write(f"{s.name}\t{s.kind}\n")
        for name, why in skipped.items():
            sys.stdout.write(f"{name}\tskipped: {why}\n")
        return 0
    if args.video is None or args.gt is None or args.output is None:
        parser.error("VIDEO, GT.json and -o OUT.json are required (or --list)")
    try:
        result = run_all_baselines(args.video, args.gt, args.methods, args.objects)
    except InputError as err:
        sys.stderr.write(f"baselines: error: {err}\n")
        return 2
    args.output.parent.mkdir(parents=True, exist_ok=True)
    tmp = args.output.with_suffix(args.output.suffix + ".tmp")
    tmp.write_text(json.dumps(result))
    tmp.replace(args.output)
    return 0


if __name__ == "__main__":
    sys.exit(main())
