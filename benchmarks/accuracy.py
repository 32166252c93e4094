"""NEMO against the baselines (paper section IV-D): errors, tables and bar charts.

Three settings: the tabletop rearrange video, the bin sweep video (demo world, ground truth
from the renderer) and the real person clip (labels from `benchmarks.real_clip`).

Metric, per object and method, over the frames where the object is visible and that come
after the baselines' init frame (the same frames for every method):

- error = Euclidean distance to the true position / image diagonal;
- its mean, and the fraction of frames under 5 % of the diagonal;
- standard errors from 2-second blocks of frames (neighbouring frames are not independent,
  so a per-frame standard error would be too small).

A setting's figure pools every object's frames.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.baselines import (
    GroundTruth,
    ObjectTruth,
    init_frame,
    load_ground_truth,
    predictions_xy,
)

logger = logging.getLogger(__name__)

ROOT = Path(__file__).resolve().parents[1]
THRESHOLD = 0.05  # "under 5 % of the diagonal"
BLOCK_SECONDS = 2.0  # block length of the standard errors, s

NEMO_OFFSET = "NEMO + init offset"

SUPERVISION = {
    "nemo": "none: a video of the object moving and videos without it",
    "nemo_offset": "true position in the init frame (shifts NEMO's estimates by its error there)",
    "template": "true box and position in the init frame (the template is cut there)",
    "tracker": "true box and position in the init frame (the tracker starts there)",
}


@dataclass(frozen=True)
class Setting:
    """One benchmark setting of the demo world.

    Attributes:
        key: short name (``tabletop``, ``bin``).
        title: for the docs.
        test_video: the multi-object test video.
        ground_truth: its ground-truth JSON.
        objects_dir: folder of the training videos ``<object>.mp4``; the other ``.mp4``
            files there (``hand_only.mp4``, ...) are extra negatives for every object.
    """

    key: str
    title: str
    test_video: Path
    ground_truth: Path
    objects_dir: Path

    def training_videos(self, obj: str, objects: Sequence[str]) -> tuple[Path, list[Path]]:
        """Positive video of ``obj``; negatives: the other objects' videos + the extras."""
        videos = sorted(self.objects_dir.glob("*.mp4"))
        positive = self.objects_dir / f"{obj}.mp4"
        negatives = [v for v in videos if v != positive]
        others = [v for v in negatives if v.stem in objects]
        extras = [v for v in negatives if v.stem not in objects]
        return positive, others + extras


def demo_settings(root: Path = ROOT) -> dict[str, Setting]:
    """The demo world's two settings (docs/design.md layout of ``demos/``)."""
    d = root / "demos"
    return {
        "tabletop": Setting(
            "tabletop",
            "Tabletop: five objects rearranged by a hand (learning from demonstration)",
            d / "test" / "rearrange.mp4",
            d / "test" / "rearrange.json",
            d / "objects",
        ),
        "bin": Setting(
            "bin",
            "Bin: five objects swept by a robot arm (learning from interaction)",
            d / "bin" / "test" / "sweep.mp4",
            d / "bin" / "test" / "sweep.json",
            d / "bin" / "objects",
        ),
    }


# ------------------------------------------------------------------------------- metrics


@dataclass(frozen=True)
class Score:
    """Summary of normalised errors.

    Attributes:
        mean: mean error, fraction of the image diagonal.
        sem: its block standard error.
        under: fraction of frames with error < `THRESHOLD`.
        under_sem: its block standard error.
        median: median error, fraction of the diagonal.
        n: frames scored.
    """

    mean: float
    sem: float
    under: float
    under_sem: float
    median: float
    n: int

    def to_dict(self) -> dict[str, float]:
        return {
            k: (None if isinstance(v, float) and not math.isfinite(v) else v)
            for k, v in self.__dict__.items()
        }


def block_sem(values: np.ndarray, blocks: np.ndarray) -> float:
    """Standard error of the mean of ``values`` from the means of its blocks.

    Args:
        values: (K,) float.
        blocks: (K,) int block id per value (e.g. object * 10^6 + frame // block_len).

    Returns:
        std of the block means / sqrt(number of blocks); NaN with fewer than 2 blocks.
    """
    ids = np.unique(blocks)
    if len(ids) < 2:
        return float("nan")
    means = np.array([values[blocks == i].mean() for i in ids])
    return float(means.std(ddof=1) / math.sqrt(len(ids)))


def score(errors: np.ndarray, blocks: np.ndarray) -> Score:
    """`Score` of (K,) normalised errors with their (K,) block ids."""
    if len(errors) == 0:
        nan = float("nan")
        return Score(nan, nan, nan, nan, nan, 0)
    under = (errors < THRESHOLD).astype(float)
    return Score(
        mean=float(errors.mean()),
        sem=block_sem(errors, blocks),
        under=float(under.mean()),
        under_sem=block_sem(under, blocks),
        median=float(np.median(errors)),
        n=int(len(errors)),
    )


def eval_frames(
    truth: ObjectTruth, segments: Sequence[tuple[int, int]], inits: Sequence[int]
) -> np.ndarray:
    """Frame indices scored for an object: visible, inside a segment, after its init frame."""
    mask = np.zeros(len(truth.visible), dtype=bool)
    for (_start, end), t0 in zip(segments, _inits_per_segment(segments, inits), strict=True):
        if t0 is not None:
            mask[t0 + 1 : end] = True
    mask &= truth.visible & np.isfinite(truth.xy).all(axis=1)
    return np.flatnonzero(mask)


def _inits_per_segment(
    segments: Sequence[tuple[int, int]], inits: Sequence[int]
) -> list[int | None]:
    out: list[int | None] = []
    for start, end in segments:
        out.append(next((t for t in inits if start <= t < end), None))
    return out


def init_offset(
    pred: np.ndarray, truth: ObjectTruth, segments: Sequence[tuple[int, int]], inits: Sequence[int]
) -> np.ndarray:
    """Shift (N, 2) predictions in each segment by their error in the segment's init frame.

    This gives NEMO the one-frame supervision the baselines get (the true position in the
    init frame); it removes a constant offset between the point NEMO locks onto and the
    labelled point (e.g. a person's head vs the centroid of their silhouette).
    """
    out = np.full_like(pred, np.nan)
    for (start, end), t0 in zip(segments, _inits_per_segment(segments, inits), strict=True):
        if t0 is not None and np.isfinite(pred[t0]).all():
            out[start:end] = pred[start:end] + (truth.xy[t0] - pred[t0])
    return out


def normalised_errors(pred: np.ndarray, true: np.ndarray, diagonal: float) -> np.ndarray:
    """(K,) distance between (K, 2) predictions and truths / diagonal; NaN predictions -> 1.0.

    A method without an estimate in a scored frame (never the case for the methods here)
    is charged the largest error one can make, rather than being silently skipped.
    """
    err = np.linalg.norm(pred - true, axis=1) / diagonal
    return np.where(np.isfinite(err), err, 1.0)


# ---------------------------------------------------------------------------------- NEMO


def _frames_digest(frames: np.ndarray) -> str:
    return "frames:" + hashlib.sha256(np.ascontiguousarray(frames).tobytes()).hexdigest()


def cache_key(positive: Any, negatives: Sequence[Any], config: dict[str, Any]) -> str:
    """`train_cached`'s key: `lfd_nemo.pipeline.fingerprint` of the videos' contents (paths
    or `lfd_nemo.video.Video` objects) and ``config`` (a `TrainConfig.to_dict()`)."""
    from lfd_nemo.pipeline import fingerprint
    from lfd_nemo.video import Video, file_digest

    def digest(v: Any) -> str:
        return _frames_digest(v.frames) if isinstance(v, Video) else file_digest(v)

    return fingerprint(digest(positive), [digest(n) for n in negatives], config)


def train_cached(
    positive: Any, negatives: Sequence[Any], config: Any, cache_dir: Path, name: str
) -> tuple[Any, bool]:
    """Train a detector, or load it from ``cache_dir`` when trained before on the same data.

    The key is `lfd_nemo.pipeline.fingerprint` of the videos' contents and the config, the
    same key ``lfd-nemo extract`` uses, so pointing ``cache_dir`` at the extract cache shares
    detectors both ways.

    Args:
        positive: path or `lfd_nemo.video.Video`.
        negatives: paths or `Video` objects.
        config: `lfd_nemo.TrainConfig`.
        cache_dir: the cache root (detectors live in ``cache_dir/detectors``).
        name: object name stored in the detector.

    Returns:
        ``(detector, was_cached)``.
    """
    from lfd_nemo.detector import Detector
    from lfd_nemo.train import train_detector

    fp = cache_key(positive, negatives, config.to_dict())
    path = cache_dir / "detectors" / f"{fp}.pt"
    if path.is_file() and path.with_suffix(".json").is_file():
        try:
            return Detector.load(path), True
        except Exception as err:  # a corrupt cache entry is retrained, never fatal
            logger.warning("cached detector %s unreadable (%s): training again", path, err)
    det = train_detector(positive, list(negatives), config)
    det.name = name
    det.metadata.update(fingerprint=fp)
    det.save(path)
    return det, False


def _detections_dict(det: Any, video: Any, cached: bool) -> dict:
    t0 = time.perf_counter()
    d = det.detect_video(video)
    return {
        "xy": np.round(d.xy, 3).tolist(),
        "confidence": np.round(d.confidence.astype(float), 4).tolist(),
        "present": d.present.tolist(),
        "cached": cached,
        "train_seconds": det.metadata.get("seconds"),
        "detect_fps": len(d.xy) / max(1e-9, time.perf_counter() - t0),
        "threshold": float(det.threshold),
    }


def nemo_demo(
    setting: Setting, config: Any, cache_dir: Path, objects: Sequence[str] | None = None
) -> dict:
    """Train (or load) one detector per object and detect in the test video.

    Returns:
        ``{"objects": {obj: {"xy", "confidence", "present", "cached", "train_seconds",
        "detect_fps", "threshold"}}, "config": {...}}``.
    """
    truth = load_ground_truth(setting.ground_truth)
    names = list(truth.objects) if objects is None else list(objects)
    out: dict[str, Any] = {"config": config.to_dict(), "objects": {}}
    for name in names:
        positive, negatives = setting.training_videos(name, list(truth.objects))
        det, cached = train_cached(positive, negatives, config, cache_dir, name)
        out["objects"][name] = _detections_dict(det, setting.test_video, cached)
        logger.info("NEMO %s/%s: %s", setting.key, name, "cached" if cached else "trained")
    return out


def nemo_real(gt_path: Path, clip: Path, config: Any, cache_dir: Path) -> dict:
    """NEMO on the real clip: train on the training visitors, detect in the test segments.

    Positives are the training frames labelled present, negatives the training frames
    labelled empty (`benchmarks.real_clip`), each kept in clip order.
    """
    from lfd_nemo.video import Video, read_video

    truth = load_ground_truth(gt_path)
    data = json.loads(Path(gt_path).read_text())
    person = truth.objects["person"]
    train = truth.train_frames
    labelled_present = np.isfinite(person.xy).all(axis=1)
    size = config.input_size((truth.width, truth.height))
    small = read_video(clip, size)
    pos = Video(
        small.frames[train[labelled_present[train]]], small.original_size, small.fps, small.path
    )
    neg = Video(
        small.frames[train[~labelled_present[train]]], small.original_size, small.fps, small.path
    )
    det, cached = train_cached(pos, [neg], config, cache_dir, "person")
    # test frames: every frame of the test segments and of the empty gaps after them
    test_ranges = [(a, _gap_end(b, truth)) for a, b in data["segments"]]
    keep = np.concatenate([np.arange(a, b) for a, b in test_ranges])
    t0 = time.perf_counter()
    d = det.detect(small.frames[keep], small.original_size)
    detect_fps = len(keep) / max(1e-9, time.perf_counter() - t0)
    xy = np.full((truth.num_frames, 2), np.nan)
    conf = np.full(truth.num_frames, np.nan)
    present = np.zeros(truth.num_frames, dtype=bool)
    xy[keep], conf[keep], present[keep] = d.xy, d.confidence, d.present
    obj = {
        "xy": [None if not np.isfinite(p).all() else [round(float(v), 3) for v in p] for p in xy],
        "confidence": [None if not np.isfinite(c) else round(float(c), 4) for c in conf],
        "present": present.tolist(),
        "cached": cached,
        "train_seconds": det.metadata.get("seconds"),
        "detect_fps": detect_fps,
        "threshold": float(det.threshold),
        "test_ranges": test_ranges,
    }
    return {"config": config.to_dict(), "objects": {"person": obj}}


def _gap_end(end: int, truth: GroundTruth) -> int:
    """End of the empty gap after a segment: the next labelled-present frame, or the clip end."""
    person = truth.objects["person"]
    present = np.isfinite(person.xy).all(axis=1)
    later = np.flatnonzero(present[end:])
    return end + int(later[0]) if len(later) else truth.num_frames


# ------------------------------------------------------------------------------- scoring


def score_setting(
    key: str, title: str, gt_path: Path, baselines: dict, nemo: dict, real_labels: Any | None = None
) -> dict:
    """Scores of every method on every object of a setting (a JSON-able dict).

    Args:
        key: setting key.
        title: setting title.
        gt_path: ground-truth JSON.
        baselines: `benchmarks.baselines.run_all_baselines` output.
        nemo: `nemo_demo` / `nemo_real` output.
        real_labels: for the real clip, `benchmarks.real_clip.RealClipLabels`: adds the
            fraction of detections inside the person's box and NEMO's presence accuracy
            on the test frames.

    Returns:
        ``{"key", "title", "diagonal", "objects", "skipped", "methods": {name: {"kind",
        "supervision", "all": Score, "per_object": {obj: Score}, ...}}}``.
    """
    from benchmarks.real_clip import inside_box

    truth = load_ground_truth(gt_path)
    diag = truth.diagonal
    block = max(1, int(round(BLOCK_SECONDS * _fps(gt_path))))
    objects = [o for o in truth.objects if o in nemo["objects"]]
    methods: dict[str, dict] = {"NEMO": {"kind": "nemo"}, NEMO_OFFSET: {"kind": "nemo_offset"}}
    for name, m in baselines["methods"].items():
        methods[name] = {"kind": m["kind"]}
    frames_of: dict[str, np.ndarray] = {}
    inits_of: dict[str, list[int]] = {}
    for obj in objects:
        inits_of[obj] = _inits(baselines, obj, truth)
        frames_of[obj] = eval_frames(truth.objects[obj], truth.segments, inits_of[obj])
    result: dict[str, Any] = {
        "key": key,
        "title": title,
        "diagonal": diag,
        "frame_size": [truth.width, truth.height],
        "objects": objects,
        "frames_scored": {o: int(len(f)) for o, f in frames_of.items()},
        "skipped": baselines.get("skipped", {}),
        "opencv": baselines.get("opencv"),
        "methods": {},
    }
    for name, info in methods.items():
        all_err, all_blocks, all_inside = [], [], []
        per_object = {}
        for i, obj in enumerate(objects):
            t = frames_of[obj]
            if info["kind"] in ("nemo", "nemo_offset"):
                pred = np.array(
                    [[np.nan, np.nan] if p is None else p for p in nemo["objects"][obj]["xy"]],
                    float,
                )
                if info["kind"] == "nemo_offset":
                    pred = init_offset(pred, truth.objects[obj], truth.segments, inits_of[obj])
            else:
                pred = predictions_xy(baselines, name, obj)
            err = normalised_errors(pred[t], truth.objects[obj].xy[t], diag)
            blocks = i * 10**6 + t // block
            per_object[obj] = score(err, blocks).to_dict()
            all_err.append(err)
            all_blocks.append(blocks)
            if real_labels is not None:
                all_inside.append(inside_box(pred[t], truth.objects[obj].box[t]))
        err = np.concatenate(all_err) if all_err else np.zeros(0)
        entry = {
            "kind": info["kind"],
            "supervision": SUPERVISION[info["kind"]],
            "all": score(
                err, np.concatenate(all_blocks) if all_blocks else np.zeros(0, int)
            ).to_dict(),
            "per_object": per_object,
        }
        if all_inside:
            entry["inside_box"] = float(np.concatenate(all_inside).mean())
        seconds = baselines["methods"].get(name, {}).get("seconds")
        if seconds is not None:
            entry["seconds"] = seconds
        result["methods"][name] = entry
    result["nemo"] = _nemo_extras(truth, nemo, objects, real_labels)
    return result


def _inits(baselines: dict, obj: str, truth: GroundTruth) -> list[int]:
    """The baselines' init frames of ``obj`` (the same for all); computed if none ran."""
    for m in baselines["methods"].values():
        return list(m["objects"][obj]["init_frames"])
    firsts = (init_frame(truth.objects[obj], a, b) for a, b in truth.segments)
    return [t for t in firsts if t is not None]


def _fps(gt_path: Path) -> float:
    return float(json.loads(Path(gt_path).read_text()).get("fps") or 15.0)


def _nemo_extras(
    truth: GroundTruth, nemo: dict, objects: Sequence[str], real_labels: Any | None
) -> dict:
    """NEMO's presence decisions vs visibility, training seconds, detection speed."""
    out: dict[str, Any] = {}
    for obj in objects:
        d = nemo["objects"][obj]
        present = np.asarray(d["present"], dtype=bool)
        if real_labels is not None:
            _, _, test = real_labels.split()
            vis = real_labels.present[test]
            pres = present[test]
        else:
            vis = truth.objects[obj].visible[: len(present)]
            pres = present[: len(vis)]
        tpr = float(pres[vis].mean()) if vis.any() else None
        tnr = float((~pres[~vis]).mean()) if (~vis).any() else None
        out[obj] = {
            "present_given_visible": tpr,
            "absent_given_invisible": tnr,
            "invisible_frames": int((~vis).sum()),
            "train_seconds": d.get("train_seconds"),
            "cached": d.get("cached"),
            "detect_fps": d.get("detect_fps"),
        }
    return out


# -------------------------------------------------------------------------------- report

_COLOURS = {
    "nemo": "#2ca02c",
    "nemo_offset": "#98df8a",
    "template": "#1f77b4",
    "tracker": "#9467bd",
}


def plot_setting(result: dict, path: Path) -> Path | None:
    """Bar chart like the paper's comparison figure: mean error and fraction < 5 %.

    Returns the path, or None when matplotlib is not installed (the docs keep the tables).
    """
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        logger.warning("matplotlib not installed: no plot %s (pip install matplotlib)", path)
        return None
    names = list(result["methods"])
    ms = [result["methods"][n] for n in names]
    colours = [_COLOURS[m["kind"]] for m in ms]
    mean = [100 * (m["all"]["mean"] or 0) for m in ms]
    sem = [100 * (m["all"]["sem"] or 0) for m in ms]
    under = [100 * (m["all"]["under"] or 0) for m in ms]
    under_sem = [100 * (m["all"]["under_sem"] or 0) for m in ms]
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.6), constrained_layout=True)
    x = np.arange(len(names))
    axes[0].bar(x, mean, yerr=sem, color=colours, capsize=3)
    axes[0].set_ylabel("mean error (% of image diagonal)")
    axes[1].bar(x, under, yerr=under_sem, color=colours, capsize=3)
    axes[1].set_ylabel(f"frames with error < {100 * THRESHOLD:.0f} % (%)")
    axes[1].set_ylim(0, 100)
    for ax in axes:
        ax.set_xticks(x, names, rotation=45, ha="right", fontsize=8)
        ax.grid(axis="y", alpha=0.3)
    fig.suptitle(
        f"{result['title']} (error bars: standard errors; green NEMO, blue template "
        "matching, purple trackers)",
        fontsize=9,
    )
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _pct(v: float | None, digits: int = 1) -> str:
    return "-" if v is None else f"{100 * v:.{digits}f}"


def markdown_setting(result: dict, plot: str | None) -> str:
    """The setting's section of docs/benchmarks.md: table, supervision, notes."""
    lines = [f"### {result['title']}", ""]
    w, h = result["frame_size"]
    lines.append(
        f"{w}x{h} frames (diagonal {result['diagonal']:.0f} px); frames scored per object: "
        + ", ".join(f"{o} {n}" for o, n in result["frames_scored"].items())
        + "."
    )
    lines.append("")
    if plot:
        lines += [f"![{result['key']}]({plot})", ""]
    objs = result["objects"]
    real = any("inside_box" in m for m in result["methods"].values())
    head = ["method", "extra supervision", "mean error % ± SE", "< 5 % of frames ± SE", "median %"]
    if real:
        head.append("inside the person's box")
    if len(objs) > 1:
        head += [f"{o} mean %" for o in objs]
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    sup_short = {
        "nemo": "none",
        "nemo_offset": "init position",
        "template": "init box",
        "tracker": "init box",
    }
    for name, m in result["methods"].items():
        a = m["all"]
        row = [
            f"**{name}**" if name == "NEMO" else name,
            sup_short[m["kind"]],
            f"{_pct(a['mean'])} ± {_pct(a['sem'])}",
            f"{_pct(a['under'], 0)} ± {_pct(a['under_sem'], 0)}",
            _pct(a["median"]),
        ]
        if real:
            row.append(_pct(m.get("inside_box"), 0) + " %")
        if len(objs) > 1:
            row += [_pct(m["per_object"][o]["mean"]) for o in objs]
        lines.append("| " + " | ".join(row) + " |")
    lines.append("")
    nemo_mean = result["methods"]["NEMO"]["all"]["mean"]
    better = [
        n
        for n, m in result["methods"].items()
        if n not in ("NEMO", NEMO_OFFSET)
        and m["all"]["mean"] is not None
        and nemo_mean is not None
        and m["all"]["mean"] <= nemo_mean
    ]
    if nemo_mean is None:
        lines.append("NEMO: no frames scored.")
    elif better:
        lines.append(
            f"**NEMO's mean error is NOT below every baseline's here**: "
            f"{', '.join(better)} did as well or better (see the notes below)."
        )
    else:
        lines.append("NEMO's mean error is below every baseline's in this setting.")
    pres = result.get("nemo", {})
    if pres:
        cells = []
        for o, p in pres.items():
            s = f"{o}: present in {_pct(p['present_given_visible'], 0)} % of visible frames"
            if p["absent_given_invisible"] is not None:
                s += (
                    f", absent in {_pct(p['absent_given_invisible'], 0)} % of "
                    f"{p['invisible_frames']} frames without it"
                )
            cells.append(s)
        lines += ["", "NEMO's presence decision (calibrated threshold): " + "; ".join(cells) + "."]
    if result.get("skipped"):
        by_reason: dict[str, list[str]] = {}
        for name, why in result["skipped"].items():
            by_reason.setdefault(why, []).append(name)
        notes = "; ".join(f"{', '.join(n)}: {why}" for why, n in by_reason.items())
        lines += ["", f"Baselines not run: {notes}."]
    lines.append("")
    return "\n".join(lines)
