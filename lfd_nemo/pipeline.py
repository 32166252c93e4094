"""`extract`: from a task to detectors, goal spec, reward spec, recording and summary.

Steps: train (or reuse from the cache) one detector per object; read both ends of every
demonstration (before the training, if any: a bad demo is said before hours of it); detect
every object there and compute the goal statistics (`goals`); write ``goal.json``,
``reward.json``, ``recording.rrd`` and ``summary.md`` into the output folder.

Detector cache: ``<cache>/detectors/<fingerprint>.pt`` + ``.json``, where the fingerprint is
the sha256 of the positive video's content digest, the sorted negatives' digests, the
training config and a format version. Any task with the same object video, negatives and
config reuses the detector. The cache folder is ``cache_dir``, else ``$LFD_NEMO_CACHE``, else
``~/.cache/lfd-nemo``. A detector is cached as soon as it is trained, so a later failure (or
Ctrl-C) never loses it. An entry that cannot be read counts as missing (warned, retrained,
replaced); ``<fingerprint>.lock`` (``flock``) makes concurrent runs train it once.

The output folder holds the previous complete result or the new one, whatever stops a run:
every output path is checked before training, and all outputs are written as temporary
files and renamed into place together at the end (`fileio.StagedFiles`); the specs record
the fingerprints of the detectors they were made with.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import os
import shutil
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from lfd_nemo.agreement import self_check_note
from lfd_nemo.config import TaskConfig
from lfd_nemo.coords import other_aspect
from lfd_nemo.demos import read_demo_ends
from lfd_nemo.errors import InputError
from lfd_nemo.fileio import (
    OutputError,
    StagedFiles,
    check_folder,
    check_output,
    check_room,
    file_lock,
    output_error,
    refuse_special,
    remove_stale_temps,
    write_text_atomic,
)
from lfd_nemo.goals import DemoEnds, goal_spec, motion_unknown, never_detected
from lfd_nemo.reward import build_reward_spec
from lfd_nemo.spec import FrameSize, GoalSpec, ObjectGoal, RewardSpec

if TYPE_CHECKING:
    from lfd_nemo.ray_backend import RayOptions
    from lfd_nemo.train_config import TrainConfig

logger = logging.getLogger(__name__)

FINGERPRINT_FORMAT = 1  # bump when what a cached detector depends on changes
# demo ends read before training are kept for the goal stage up to this size (bundled
# cow_top: 2 x 15 frames x 8 demos at 320x240, 55 MB), larger ones are read again after it
EARLY_ENDS_BYTES = 512 * 2**20


class ExtractProgress:
    """Callbacks of `extract`; the CLI subclasses it to draw progress bars. No-ops here."""

    def object_start(self, name: str, index: int, total: int, cached: bool) -> None:
        """A detector is about to be trained (`cached` False) or reused (`cached` True)."""

    def train_step(self, name: str, step: int, total: int, losses: dict[str, float]) -> None:
        """One optimiser step of `name`'s detector (``step`` of ``total``)."""

    def object_done(self, name: str, status: str, seconds: float) -> None:
        """`status` is ``"trained"``, ``"cached"`` or ``"failed"``."""

    def stage(self, message: str) -> None:
        """A later stage begins (reading demos, detecting, writing outputs)."""


@dataclass
class ExtractResult:
    """What `extract` produced.

    Attributes:
        goal: The goal spec (also in ``paths["goal"]``).
        reward: The reward spec (also in ``paths["reward"]``).
        out_dir: The output folder.
        paths: ``goal``, ``reward``, ``recording``, ``summary`` and ``detector:<object>`` files.
        trained: Objects whose detector was trained in this run.
        cached: Objects whose detector came from the cache.
        summary: The summary table (markdown).
        seconds: Wall time of the whole run.
    """

    goal: GoalSpec
    reward: RewardSpec
    out_dir: Path
    paths: dict[str, Path]
    trained: list[str] = field(default_factory=list)
    cached: list[str] = field(default_factory=list)
    summary: str = ""
    seconds: float = 0.0

    @property
    def never_detected(self) -> list[str]:
        """Objects found at no end of any demonstration."""
        return [n for n, o in self.goal.objects.items() if never_detected(o)]

    @property
    def motion_unknown(self) -> list[str]:
        """Objects found at some end, but at both ends of no demonstration (outliers of
        the goal left out): their motion, so their relevance, is unknown."""
        return [
            n for n, o in self.goal.objects.items() if motion_unknown(o) and not never_detected(o)
        ]


class ExtractError(InputError):
    """The outputs were written, but some object was never detected in the demonstrations, or
    at both ends of none (its motion, and so whether it is relevant, unknown).

    ``result`` is the task's result; ``results`` every task's of an `extract_tasks` run.
    """

    def __init__(
        self, message: str, result: ExtractResult, results: list[ExtractResult] | None = None
    ) -> None:
        super().__init__(message)
        self.result = result
        self.results = results if results is not None else [result]


def default_cache_dir() -> Path:
    """``$LFD_NEMO_CACHE`` if set, else ``~/.cache/lfd-nemo``."""
    env = os.environ.get("LFD_NEMO_CACHE")
    return Path(env).expanduser() if env else Path.home() / ".cache" / "lfd-nemo"


def fingerprint(positive_digest: str, negative_digests: list[str], config: dict[str, Any]) -> str:
    """Content address of a detector: what it was trained from and how.

    Args:
        positive_digest: `lfd_nemo.video.file_digest` of the positive video.
        negative_digests: Digests of the negative videos (order does not matter).
        config: `TrainConfig.to_dict()`.

    Returns:
        A sha256 hex digest.
    """
    payload = {
        "format": FINGERPRINT_FORMAT,
        "positive": positive_digest,
        "negatives": sorted(negative_digests),
        "config": config,
    }
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()


@dataclass
class _Planned:
    """One object's detector: where it lives in the cache and whether it is there already."""

    name: str
    positive: Path
    negatives: list[Path]
    fingerprint: str
    cached_pt: Path  # <cache>/detectors/<fingerprint>.pt
    detector: Any = None  # a readable cached Detector, None when it must be trained
    error: str | None = None  # why it cannot be trained (no negatives, a failed Ray job)
    trained: bool = False  # trained in this run before `_train_all` (on Ray), reported there


@dataclass
class _Detectors:
    detectors: dict[str, Any]
    trained: list[str]
    cached: list[str]
    files: dict[str, Path]  # object -> its .pt in the cache


def load_cached(pt: Path, fp: str, warn: bool = True) -> Any:
    """A cached detector, or None when it is missing or unreadable (then it is retrained).

    Anything that is not a whole, valid detector of fingerprint `fp` counts as missing: a
    ``.pt`` of random bytes or zero length, a foreign pickle, a ``.json`` without
    ``input_size`` or ``threshold``, a pair written by two different runs, the best-so-far
    model of an interrupted training. Each is logged as
    a warning (unless not `warn`: a second look at an entry already warned about), and the
    retrained detector replaces it.
    """
    from lfd_nemo.detector import Detector

    if not pt.exists() and not pt.with_suffix(".json").exists():
        return None
    try:
        det = Detector.load(pt)
    except InputError as err:
        if warn:
            logger.warning("cached detector %s is unreadable (%s): training it again", pt, err)
        return None
    if det.metadata.get("interrupted"):
        # `train --keep-interrupted` records the fingerprint too: its best-so-far model is
        # not the finished detector the cache promises
        if warn:
            logger.warning("cached detector %s was interrupted in training: training it again", pt)
        return None
    if det.metadata.get("fingerprint") != fp:
        if not warn:
            return None
        logger.warning(
            "cached detector %s records fingerprint %r, not its file name: training it again",
            pt,
            det.metadata.get("fingerprint"),
        )
        return None
    return det


def _plan(task: TaskConfig, cache: Path, retrain: bool, here: bool = True) -> list[_Planned]:
    """Fingerprint every object's detector and look it up in the cache (nothing is trained);
    `here`: the detectors train on this machine (not on Ray), whose memory is checked."""
    from lfd_nemo.video import file_digest, video_size

    cfg = task.train_config()
    digests: dict[Path, str] = {}
    sizes: dict[Path, tuple[int, int]] = {}

    def digest(p: Path) -> str:
        if p not in digests:
            digests[p] = file_digest(p)
        return digests[p]

    def size_of(p: Path) -> tuple[int, int]:  # each video's first frame decoded once
        if p not in sizes:
            sizes[p] = video_size(p)
        return sizes[p]

    plans = []
    for name in task.objects:
        positive, negatives = task.objects[name], task.negatives_for(name)
        fp = fingerprint(digest(positive), [digest(n) for n in negatives], cfg.to_dict())
        plan = _Planned(name, positive, negatives, fp, cache / "detectors" / f"{fp}.pt")
        if not negatives:
            plan.error = (
                f"object '{name}' has no negative videos: add another object or a "
                f"'negatives' video showing the scene without it"
            )
        elif not retrain:
            plan.detector = load_cached(plan.cached_pt, fp)
        if plan.detector is None and plan.error is None:
            plan.error = _untrainable(positive, negatives, digest, size_of, cfg, task, here)
        plans.append(plan)
    return plans


def _say_untrainable(plans: list[list[_Planned]], ray: bool) -> None:
    """Log, before anything trains, why each detector that cannot be trained cannot, so
    that a long run says it at once. The run stops with the first task that has one
    (`_train_all`, after training that task's other detectors), in an error that names its
    reasons: if nothing trains before that error (here, or on Ray for every task), that
    task's reasons are left to it (one line, not the same reason twice)."""
    failing = [k for k, ps in enumerate(plans) if any(p.error is not None for p in ps)]
    if not failing:
        return
    first = failing[0]
    before = plans if ray else plans[: first + 1]
    trains = any(p.detector is None and p.error is None for ps in before for p in ps)
    said = set() if trains else {p.fingerprint for p in plans[first]}
    for p in (p for ps in plans for p in ps):
        if p.error is not None and p.fingerprint not in said:  # tasks share detectors
            said.add(p.fingerprint)
            logger.error("the detector of '%s' cannot be trained: %s", p.name, p.error)


def _untrainable(
    positive: Path,
    negatives: list[Path],
    digest: Callable[[Path], str],
    size_of: Callable[[Path], tuple[int, int]],
    cfg: TrainConfig,
    task: TaskConfig,
    here: bool = True,
) -> str | None:
    """Why `train_detector` would refuse these videos, found before anything trains (a
    negative with the positive's content, another object's included, or of another aspect
    ratio, a positive shorter than ``cfg.d_max + 1`` frames, a training that needs more
    memory than this machine has, where it trains `here`); None: none. `digest` and
    `size_of`: the task's `file_digest` and `video_size`, each video's computed once."""
    from lfd_nemo.video import declared_frame_count, frame_count, require_same_cameras

    for n in negatives:
        if digest(n) == digest(positive):
            other = next((k for k, v in task.objects.items() if v == n), None)
            if other is not None:  # the task names no such negative: two copies of a video
                return (
                    f"the video of object '{other}' ('{n}') has the same content as this "
                    f"one's ('{positive}'): film each object in a video of its own"
                )
            return (
                f"negative video '{n}' has the same content as the positive video "
                f"'{positive}': pass a video without the object"
            )
    try:
        size = size_of(positive)
        require_same_cameras(positive, size, negatives, size_of)
        if here:  # a Ray worker checks its own (`train_detector`)
            cfg.check_memory(cfg.input_size(size))
        frames = cfg.d_max + 1
        if not positive.is_dir() and declared_frame_count(positive) > 1.1 * frames + 2:
            return None  # surely long enough: no decoding pass just to count (train decodes it)
        count = frame_count(positive)
    except InputError as err:
        return str(err)
    if count < frames:
        return (
            f"positive video '{positive}' has {count} frames but at least {frames} are needed "
            f"(the variation loss compares frames that far apart): use a longer video or "
            f"lower d_max"
        )
    return None


def _train_all(
    task: TaskConfig,
    plans: list[_Planned],
    retrain: bool,
    progress: ExtractProgress,
) -> _Detectors:
    """Train every planned detector that is not cached; each lands in the cache at once.

    A lock file per cache entry (``<fingerprint>.lock``) makes concurrent runs on one cache
    train each detector once: the second run waits, then loads what the first one trained.
    """
    from lfd_nemo.train import train_detector

    cfg = task.train_config()
    result = _Detectors({}, [], [], {})
    failures: list[str] = []
    cache_dir = plans[0].cached_pt.parent if plans else Path()
    for i, plan in enumerate(plans):
        name, t0 = plan.name, time.perf_counter()
        try:
            if plan.error is not None:  # said at planning (`_say_untrainable`) or by its Ray job
                failures.append(f"{name}: {plan.error}")
                progress.object_done(name, "failed", time.perf_counter() - t0)
                continue
            det, status = plan.detector, "trained" if plan.trained else "cached"
            if plan.trained:  # on Ray: its progress was reported as the job finished
                result.trained.append(name)
                result.detectors[name], result.files[name] = det, plan.cached_pt
                continue
            if det is None:
                lock = plan.cached_pt.with_suffix(".lock")

                def waiting(name: str = name) -> None:
                    logger.info(
                        "waiting for another lfd-nemo run that trains the detector of '%s'", name
                    )

                with file_lock(lock, on_wait=waiting):
                    if not retrain:  # another run may have trained it while we waited
                        det = load_cached(plan.cached_pt, plan.fingerprint, warn=False)
                    progress.object_start(name, i, len(plans), cached=det is not None)
                    if det is None:
                        det = _train_one(plan, cfg, progress, train_detector)
                        status = "trained"
            else:
                progress.object_start(name, i, len(plans), cached=True)
            (result.trained if status == "trained" else result.cached).append(name)
            result.detectors[name] = det
            result.files[name] = plan.cached_pt
            progress.object_done(name, status, time.perf_counter() - t0)
        except OutputError:
            progress.object_done(name, "failed", time.perf_counter() - t0)
            raise  # the cache cannot be written: training the others would be lost as well
        except InputError as err:
            logger.error("detector of '%s' failed: %s", name, err)
            failures.append(f"{name}: {err}")
            progress.object_done(name, "failed", time.perf_counter() - t0)
    if failures:
        kept = ", ".join(result.detectors) or "none"
        raise InputError(
            f"{len(failures)} of {len(plans)} detectors failed ({'; '.join(failures)}); "
            f"finished detectors are kept in {cache_dir} ({kept}): fix the inputs "
            f"and run again"
        )
    return result


def _detector_records(detectors: dict[str, Any], demos: list[DemoEnds]) -> dict[str, Any]:
    """What the recording shows of each detector: its end-frame detections and heatmaps."""
    import numpy as np

    from lfd_nemo.viz import DetectorRecord

    # every demo's first frame, then every demo's last frame (DetectorRecord's row order)
    ends = np.concatenate([d.first_frames[:1] for d in demos] + [d.last_frames[:1] for d in demos])
    return {
        n: DetectorRecord(det.threshold, det.metadata, det.detect(ends), det.heatmaps(ends))
        for n, det in detectors.items()
    }


def _train_one(plan: _Planned, cfg: Any, progress: ExtractProgress, train: Any) -> Any:
    """Train one detector and save it into the cache (only when it finished)."""

    def on_step(step: int, total: int, losses: dict[str, float]) -> None:
        progress.train_step(plan.name, step, total, losses)

    det = train(plan.positive, plan.negatives, cfg, on_step=on_step)
    if det.metadata.get("interrupted"):
        # train_detector returns the best model so far on Ctrl-C; do not cache it as if it
        # were finished.
        raise KeyboardInterrupt
    return cache_detector(det, plan)


def cache_detector(det: Any, plan: _Planned) -> Any:
    """Name a freshly trained detector after its plan, record its inputs, save it in the cache."""
    det.name = plan.name
    record_inputs(det, plan.positive, plan.negatives, plan.fingerprint)
    det.save(plan.cached_pt)
    return det


def record_inputs(det: Any, positive: Path, negatives: Sequence[Path], fp: str) -> None:
    """Write into a detector's metadata what it was trained from: its fingerprint (the cache
    key, `fingerprint`) and its videos' paths."""
    det.metadata.update(
        fingerprint=fp, positive=str(positive), negatives=[str(n) for n in negatives]
    )


def _check_cache_room(
    tasks: Sequence[TaskConfig], plans: list[list[_Planned]], folder: Path
) -> None:
    """A cache on a disk without room for the detectors to train is said before the first
    trains (its write would fail after it, and the run stop there)."""
    from lfd_nemo.detector import saved_bytes

    need: dict[str, int] = {}  # fingerprint -> bytes: one detector for tasks that share it
    for task, task_plans in zip(tasks, plans, strict=True):
        c = task.train_config()
        for p in task_plans:
            if p.detector is None and p.error is None:
                need[p.fingerprint] = saved_bytes(c.depth, c.channels, c.extent, c.half_blocks)
    n = len(need)
    check_room(folder, sum(need.values()), f"{n} detector{'s' * (n != 1)} of this run")


def _read_demos_before_training(
    tasks: Sequence[TaskConfig], plans: list[list[_Planned]], progress: ExtractProgress
) -> list[tuple[list[DemoEnds], FrameSize] | None]:
    """Every task's demonstration ends, read before any detector trains, so that a demo
    that cannot be decoded (an error) or is cut off (a warning) is said before the training
    and not after it. Kept for the goal stage while they fit in `EARLY_ENDS_BYTES` in all
    (None: decoded again there, the warning said again); with nothing to train (all cached,
    or only detectors that cannot train), the goal stage or the failure is next."""
    if not _trains_any(plans):
        return [None] * len(tasks)
    progress.stage("reading demonstrations")
    kept: list[tuple[list[DemoEnds], FrameSize] | None] = []
    total = 0
    for task in tasks:
        try:
            ends = read_demo_ends(task.demonstrations, datasets=task.datasets)
        except InputError as err:
            raise InputError(f"task '{task.name}': {err}" if len(tasks) > 1 else str(err)) from None
        _say_other_camera(task, ends[1])
        size = sum(d.first_frames.nbytes + d.last_frames.nbytes for d in ends[0])
        fits = total + size <= EARLY_ENDS_BYTES
        kept.append(ends if fits else None)
        total += size if fits else 0
    return kept


def _trains_any(plans: list[list[_Planned]]) -> bool:
    """Whether any detector of these tasks is to be trained (not cached, not refused)."""
    return any(p.detector is None and p.error is None for ps in plans for p in ps)


def _say_other_camera(task: TaskConfig, frame_size: FrameSize) -> None:
    """Warn where an object's video has another aspect ratio than the demonstrations: they
    were most likely filmed with another camera or framing, and its detector sees them
    squashed (`coords.other_aspect`). One warning per task, naming every such object."""
    from lfd_nemo.video import video_size

    demo = (frame_size.width, frame_size.height)
    other = []
    for name, path in task.objects.items():
        try:
            size = video_size(path)
        except InputError:
            continue  # the detector is cached (its video gone), or its training says why
        if other_aspect(size, demo):
            other.append(f"'{name}' {size[0]}x{size[1]}")
    if other:
        logger.warning(
            "task %s: the demonstrations are %dx%d but the videos of %s (another aspect "
            "ratio: another camera, or turned?): the detectors see the demonstrations "
            "squashed; film the demonstrations with the objects' camera, held the same way",
            task.name,
            *demo,
            ", ".join(other),
        )


def _fmt_xy(v: tuple[float, float] | None, digits: int = 1) -> str:
    return "-" if v is None else f"({v[0]:.{digits}f}, {v[1]:.{digits}f})"


def summary_table(goal: GoalSpec) -> str:
    """A markdown table, per object: relevant, motion, goal frame, goal mean +- 3-sigma, notes.

    The goal is given in its frame: image pixels, or the offset (px) from the reference
    object's detection (``frame`` = ``cube`` for ``{"relative_to": "cube"}``).
    """
    rows = [
        (
            "object",
            "relevant",
            "motion px",
            "frame",
            "goal mean (x, y) px",
            "+- 3 sigma (x, y) px",
            "notes",
        ),
    ]
    for name, o in goal.objects.items():
        notes = "; ".join(o.notes) if o.notes else ""
        g = o.frame_goal
        rows.append(
            (
                name,
                "yes" if o.relevant else "no",
                "-" if o.motion_px is None else f"{o.motion_px:.1f}",
                "image" if o.relative_to is None else f"{o.relative_to} (offset)",
                _fmt_xy(g.mean if g else None),
                _fmt_xy(g.three_sigma if g else None),
                notes,
            )
        )
    widths = [max(len(r[c]) for r in rows) for c in range(len(rows[0]) - 1)]
    lines = []
    for k, r in enumerate(rows):
        cells = [r[c].ljust(widths[c]) for c in range(len(widths))] + [r[-1]]
        lines.append(("| " + " | ".join(cells) + " |").replace("|  |", "| |"))
        if k == 0:
            lines.append("|" + "|".join("-" * (w + 2) for w in widths) + "|" + "-" * 7 + "|")
    return "\n".join(lines)


def _demo_count(goal: GoalSpec) -> int:
    return max((len(o.demos) for o in goal.objects.values()), default=0)


def _summary_markdown(
    task: TaskConfig, goal: GoalSpec, trained: list[str], cached: list[str]
) -> str:
    relevant = goal.relevant_objects
    head = [
        f"# Task `{task.name}`",
        "",
        task.description or "",
        "",
        f"{_demo_count(goal)} demonstrations, frames "
        f"{goal.frame_size.width}x{goal.frame_size.height} px, relevance threshold "
        f"{goal.relevance_px:g} px.",
        f"Relevant objects: {', '.join(relevant) if relevant else 'none'}.",
        f"Detectors trained in this run: {', '.join(trained) or 'none'}; "
        f"from the cache: {', '.join(cached) or 'none'}.",
        "",
    ]
    return "\n".join(head) + "\n" + summary_table(goal) + "\n"  # blank line before the table


def _check_outputs(task: TaskConfig, out: Path, paths: dict[str, Path]) -> None:
    """Refuse output paths that would destroy data or cannot be written, before training."""
    inputs: list[Path] = [v for _, v in task.videos()] + [d.dataset for d in task.datasets]
    if task.source is not None:
        inputs.append(Path(task.source))
    check_folder(out, what="output folder")
    for key, p in paths.items():
        what = "detector" if key.startswith("detector:") else "output"
        check_output(p, inputs=inputs, what=what)
        if what == "detector":
            check_output(p.with_suffix(".json"), inputs=inputs, what=what)


def extract(
    task: TaskConfig,
    out_dir: str | Path | None = None,
    cache_dir: str | Path | None = None,
    retrain: bool = False,
    progress: ExtractProgress | None = None,
    *,
    recording: bool = True,
    ray: RayOptions | None = None,
) -> ExtractResult:
    """Learn a task from its demonstrations: detectors, goal spec, reward spec, recording.

    Args:
        task: The validated task.
        out_dir: Output folder; default ``out/<task name>`` under the working directory.
        cache_dir: Detector cache; default `default_cache_dir`.
        retrain: Train every detector even when the cache has it.
        progress: Callbacks for progress display.
        recording: Write ``recording.rrd``.
        ray: Train the detectors that are not cached on Ray, one job each
            (`lfd_nemo.ray_train`); None (default) trains here and never imports Ray.

    Returns:
        The `ExtractResult`.

    Raises:
        InputError: A detector could not be trained (the others are kept in the cache), or
            a demonstration cannot be read (said before any training).
        ExtractError: An object was never detected in the demonstrations, or at both ends of
            none (motion unknown); the outputs were written (with ``null`` locations or
            motion) and are in ``err.result``.
    """
    return extract_tasks([task], [out_dir], cache_dir, retrain, progress, recording, ray)[0]


def extract_tasks(
    tasks: Sequence[TaskConfig],
    out_dirs: Sequence[str | Path | None] | None = None,
    cache_dir: str | Path | None = None,
    retrain: bool = False,
    progress: ExtractProgress | None = None,
    recording: bool = True,
    ray: RayOptions | None = None,
) -> list[ExtractResult]:
    """`extract` of several tasks in one run: each detector is trained once.

    Every task's outputs are checked and every detector fingerprinted before any training;
    tasks over the same objects (same videos and config) share a detector: on Ray the jobs
    are deduplicated by fingerprint before they are submitted, here a detector trained for
    one task is reused by the next.

    Args:
        tasks: The validated tasks, each with its own output folder.
        out_dirs: One output folder per task (None entries: ``out/<task name>``).
        cache_dir, retrain, progress, recording, ray: As in `extract`.

    Returns:
        One `ExtractResult` per task, in order.

    Raises:
        InputError: Two tasks write one folder; a demonstration of any task cannot be read
            (before any training); or as `extract`: a failed detector stops
            the run at its task (earlier tasks' outputs are written, later ones' are not;
            every finished detector is kept in the cache).
        ExtractError: Some task's object was never detected, or its motion is unknown: the
            first such task's error, raised after every task's outputs were written.
    """
    start = time.perf_counter()
    if ray is not None:
        from lfd_nemo.ray_backend import import_ray

        import_ray()  # a missing extra fails now, before anything is trained
    progress = progress or ExtractProgress()
    cache = Path(cache_dir).expanduser() if cache_dir is not None else default_cache_dir()
    dirs = list(out_dirs) if out_dirs is not None else [None] * len(tasks)
    outs = [_output_paths(t, d, recording) for t, d in zip(tasks, dirs, strict=True)]
    _distinct_outputs(tasks, [o for o, _ in outs])
    remove_stale_temps(cache / "detectors")
    plans = [_plan(t, cache, retrain, here=ray is None) for t in tasks]
    _say_untrainable(plans, ray is not None)
    if _trains_any(plans):
        check_folder(cache / "detectors", what="detector cache folder")
        _check_cache_room(tasks, plans, cache / "detectors")
    for plan in (p for ps in plans for p in ps if p.detector is None):
        for f in (plan.cached_pt, plan.cached_pt.with_suffix(".json")):
            refuse_special(f, "detector cache entry")  # a folder there: say so before training
    early = _read_demos_before_training(tasks, plans, progress)
    read_early = _trains_any(plans)  # and their camera checked (`_say_other_camera`)
    if ray is not None:
        from lfd_nemo.ray_train import train_on_ray

        train_on_ray(
            [(t.train_config(), ps) for t, ps in zip(tasks, plans, strict=True)], progress, ray
        )
    done: dict[str, Any] = {}  # fingerprint -> detector trained or loaded for an earlier task
    results, first_error = [], None
    for k, (task, task_plans, (out, paths)) in enumerate(zip(tasks, plans, outs, strict=True)):
        t0 = start if k == 0 else time.perf_counter()  # the first task's time includes Ray's
        for plan in task_plans:
            if plan.detector is None and plan.fingerprint in done:
                plan.detector = done[plan.fingerprint]
        dets = _train_all(task, task_plans, retrain, progress)
        done.update({p.fingerprint: dets.detectors[p.name] for p in task_plans})
        try:
            results.append(
                _goal_and_outputs(
                    task, dets, out, paths, progress, recording, t0, early[k], not read_early
                )
            )
        except ExtractError as err:
            results.append(err.result)
            first_error = first_error or err
    if first_error is not None and len(tasks) > 1:
        task = first_error.result.goal.task
        raise ExtractError(f"task '{task}': {first_error}", first_error.result, results)
    if first_error is not None:
        raise first_error
    return results


def _output_paths(
    task: TaskConfig, out_dir: str | Path | None, recording: bool
) -> tuple[Path, dict[str, Path]]:
    """A task's output folder and files, checked (before any training: a bad path fails now)."""
    out = Path(out_dir) if out_dir is not None else Path("out") / task.name
    paths = {
        "goal": out / "goal.json",
        "reward": out / "reward.json",
        "summary": out / "summary.md",
        "recording": out / "recording.rrd",
    }
    paths.update({f"detector:{n}": out / "detectors" / f"{n}.pt" for n in task.objects})
    if not recording:
        paths.pop("recording")
    _check_outputs(task, out, paths)
    for folder in (out, out / "detectors"):
        remove_stale_temps(folder)
    return out, paths


def _distinct_outputs(tasks: Sequence[TaskConfig], outs: list[Path]) -> None:
    seen: dict[Path, str] = {}
    files: set[Path] = set()
    for task, out in zip(tasks, outs, strict=True):
        if task.source is not None:
            if Path(task.source).resolve() in files:
                raise InputError(f"task file '{task.source}' is given twice: give it once")
            files.add(Path(task.source).resolve())
        key = out.resolve()
        if key in seen:
            raise InputError(
                f"tasks '{seen[key]}' and '{task.name}' would both write '{out}': give the "
                f"tasks different names (each writes out/<name>/)"
            )
        seen[key] = task.name


def _goal_and_outputs(
    task: TaskConfig,
    dets: _Detectors,
    out: Path,
    paths: dict[str, Path],
    progress: ExtractProgress,
    recording: bool,
    t0: float,
    ends: tuple[list[DemoEnds], FrameSize] | None = None,
    check_camera: bool = True,
) -> ExtractResult:
    """From trained detectors to the task's goal, reward, recording and summary files
    (`ends`: the demonstrations' ends if they were kept from before training;
    `check_camera`: warn of object videos of another aspect ratio, unless said then)."""
    if ends is None:
        progress.stage("reading demonstrations")
        ends = read_demo_ends(task.demonstrations, datasets=task.datasets)
    demos, frame_size = ends
    if check_camera:
        _say_other_camera(task, frame_size)
    progress.stage("detecting objects in the demonstrations")
    fingerprints = {n: str(d.metadata.get("fingerprint", "")) for n, d in dets.detectors.items()}
    goal = goal_spec(
        task.name,
        frame_size,
        task.relevance_px,
        demos,
        {n: d.detect for n, d in dets.detectors.items()},
    )
    goal = dataclasses.replace(
        goal, objects=_with_self_checks(goal, dets.detectors), detector_fingerprints=fingerprints
    )
    reward = build_reward_spec(goal, {n: f"detectors/{n}.pt" for n in task.objects})
    reward = dataclasses.replace(
        reward, detector_fingerprints={n: fingerprints[n] for n in reward.detectors}
    )

    progress.stage("writing outputs")
    summary = _summary_markdown(task, goal, dets.trained, dets.cached)
    # Everything is written to temporary files first and renamed into place together at the
    # end, in this order: detectors, summary, recording, goal.json, reward.json (the specs
    # last). So an interrupted run leaves the previous result or the new one; and as the
    # specs record the detectors' fingerprints, even a run killed during those few renames
    # leaves a mix that can be told (`RewardFunction.from_spec` refuses it).
    with StagedFiles() as stage:
        for name in task.objects:
            src, dst = dets.files[name], paths[f"detector:{name}"]
            for a, b in ((src, dst), (src.with_suffix(".json"), dst.with_suffix(".json"))):
                try:
                    shutil.copyfile(a, stage.path(b))
                except OSError as err:
                    raise output_error(b, err, "detector") from None
        write_text_atomic(stage.path(paths["summary"]), summary)
        if recording:
            from lfd_nemo.viz import write_recording

            progress.stage("writing the recording")
            write_recording(
                stage.path(paths["recording"]),
                goal,
                demos,
                reward=reward,
                detectors=_detector_records(dets.detectors, demos),
                summary=summary,
            )
        goal.save(stage.path(paths["goal"]))
        reward.save(stage.path(paths["reward"]))
    result = ExtractResult(
        goal=goal,
        reward=reward,
        out_dir=out,
        paths=paths,
        trained=dets.trained,
        cached=dets.cached,
        summary=summary,
        seconds=time.perf_counter() - t0,
    )
    logger.info("extract %s: done in %.1f s -> %s", task.name, result.seconds, out)
    if result.never_detected or result.motion_unknown:
        raise ExtractError(_unlearned(result, paths["summary"]), result)
    return result


def _with_self_checks(goal: GoalSpec, detectors: dict[str, Any]) -> dict[str, ObjectGoal]:
    """The goal's objects, with a note on each whose detector failed its motion self-check
    (`lfd_nemo.agreement.self_check_note`): the summary and goal.json say it beside the
    locations it may have got wrong."""
    out = {}
    for name, o in goal.objects.items():
        note = self_check_note(detectors[name].metadata)
        out[name] = o if note is None else dataclasses.replace(o, notes=[*o.notes, note])
    return out


def _unlearned(result: ExtractResult, summary: Path) -> str:
    """The one line that says which objects the demonstrations do not show, and the fix."""

    def names(objects: list[str]) -> str:
        return ", ".join(repr(m) for m in objects)

    what = []
    if result.never_detected:
        what.append(f"object(s) {names(result.never_detected)} never detected in the demos")
    if result.motion_unknown:
        what.append(
            f"object(s) {names(result.motion_unknown)} at both ends of no demo (outliers "
            f"aside): motion unknown"
        )
    return (
        f"{'; '.join(what)} (see {summary}): check that each object's own video shows it moving, "
        f"and that every demonstration's first and last frames show every object, the hand "
        f"away (tasks/README.md, step 3); a changed video retrains its detector by itself"
    )


__all__ = [
    "ExtractError",
    "ExtractProgress",
    "ExtractResult",
    "default_cache_dir",
    "extract",
    "extract_tasks",
    "fingerprint",
    "read_demo_ends",
    "summary_table",
]
