"""Detector training on Ray: one Ray task per detector that is not cached (issue 17).

`train_on_ray` takes the plans of one or more tasks (`pipeline._plan`: fingerprints and
cache lookups), submits one job per distinct fingerprint that is not cached (several tasks
over the same objects train each detector once), and writes each detector into the
driver's content-addressed cache as its job finishes, so the cache need not be shared and
a later run on one machine reuses it.

- **Jobs**: Ray tasks, not Tune trials: a detector is one function call with no
  hyper-parameter search, and Ray tasks already give what is needed here (explicit CPUs,
  retries of dead workers, cancellation) without Tune's experiment folders.
- **Threads**: each job reserves `RayOptions.cpus` CPUs and sets as many torch and OpenMP
  threads inside the worker (`ray_backend.set_threads`); with the same seed and thread
  count the detector is bit-identical to one trained by `extract` without Ray.
- **Videos**: by path when the cluster shares storage (the worker checks the video's
  digest), else their bytes through Ray's object store, put once per video
  (`RayOptions.videos`).
- **Failures**: a job whose worker dies is run again (`RayOptions.retries`, Ray's
  ``max_retries``); a job that raises (bad video) is not retried and fails that object
  only, as without Ray. Ctrl-C cancels the pending jobs; finished detectors stay cached.
- **Progress**: the driver reports each object's start when its job is submitted and its
  end when it finishes (`ExtractProgress.object_start` / `object_done`); no per-step
  progress comes back from the workers.
"""

from __future__ import annotations

import logging
import socket
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from lfd_nemo.errors import InputError
from lfd_nemo.pipeline import ExtractProgress, _Planned, cache_detector
from lfd_nemo.ray_backend import RayOptions, connect, set_threads, single_machine

logger = logging.getLogger(__name__)


@dataclass
class _Job:
    """One detector to train: its fingerprint and every task's plan that needs it."""

    label: str  # the object name (``task/object`` where two jobs share a name)
    config: dict[str, Any]
    plans: list[_Planned] = field(default_factory=list)

    @property
    def plan(self) -> _Planned:
        return self.plans[0]


def jobs_for(work: Sequence[tuple[Any, list[_Planned]]]) -> list[_Job]:
    """One job per distinct fingerprint that is not cached (plans with an error are left out).

    Args:
        work: ``(TrainConfig, plans)`` of each task.
    """
    by_fp: dict[str, _Job] = {}
    for cfg, plans in work:
        for plan in plans:
            if plan.detector is not None or plan.error is not None:
                continue
            job = by_fp.setdefault(plan.fingerprint, _Job(plan.name, cfg.to_dict()))
            job.plans.append(plan)
    jobs = list(by_fp.values())
    names = [j.label for j in jobs]
    for job in jobs:
        if names.count(job.label) > 1:  # two different detectors of one name (two tasks)
            job.label = f"{job.label} ({job.plan.fingerprint[:8]})"
    return jobs


def train_on_ray(
    work: Sequence[tuple[Any, list[_Planned]]],
    progress: ExtractProgress,
    options: RayOptions,
) -> None:
    """Train every planned detector that is not cached on Ray and cache it on the driver.

    On return each plan's ``detector`` is set (``trained`` True), or its ``error`` says why
    its job failed: `pipeline._train_all` then reports it like a local failure.

    Raises:
        KeyboardInterrupt: Ctrl-C; pending jobs were cancelled, finished ones are cached.
        OutputError: The cache cannot be written (pending jobs are cancelled).
    """
    jobs = jobs_for(work)
    if not jobs:
        return
    with connect(options) as ray:
        mode = options.videos
        if mode == "auto":
            mode = "path" if single_machine(ray) else "store"
        logger.info("training %d detectors on Ray (videos by %s)", len(jobs), mode)
        remote = ray.remote(_train_job).options(
            num_cpus=options.cpus, max_retries=options.retries, retry_exceptions=False
        )
        shipped: dict[Path, Any] = {}  # video -> its bytes' ObjectRef, put once
        running: dict[Any, tuple[_Job, float]] = {}
        for i, job in enumerate(jobs):
            videos = [_video_ref(ray, p, mode, shipped) for p in _videos(job.plan)]
            progress.object_start(job.label, i, len(jobs), cached=False)
            ref = remote.remote(job.config, videos, options.cpus)
            running[ref] = (job, time.perf_counter())
        _collect(ray, running, progress)


def _videos(plan: _Planned) -> list[Path]:
    return [plan.positive, *plan.negatives]


def _collect(ray: Any, running: dict[Any, tuple[_Job, float]], progress: ExtractProgress) -> None:
    """Cache each detector as its job finishes; on Ctrl-C or a cache error cancel the rest."""
    pending = list(running)
    try:
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for ref in done:
                job, t0 = running[ref]
                _finish(ray, ref, job, progress, time.perf_counter() - t0)
    except BaseException:
        for ref in pending:
            ray.cancel(ref, force=True)
        raise


def _finish(ray: Any, ref: Any, job: _Job, progress: ExtractProgress, seconds: float) -> None:
    from ray.exceptions import RayError, RayTaskError

    try:
        files = ray.get(ref)
    except RayTaskError as err:
        cause = err.cause if isinstance(err.cause, InputError) else None
        message = str(cause) if cause is not None else f"the Ray job raised {err.cause!r}"
        _failed(job, message, progress, seconds)
        return
    except RayError as err:  # the worker died more often than it was retried, or was lost
        _failed(job, f"the Ray job failed: {type(err).__name__}", progress, seconds)
        return
    det = _cache(job, files)
    for plan in job.plans:
        plan.detector, plan.trained = det, True
    logger.debug("%s: trained on %s in %.1f s", job.label, files["node"], files["seconds"])
    progress.object_done(job.label, "trained", seconds)


def _failed(job: _Job, message: str, progress: ExtractProgress, seconds: float) -> None:
    logger.error("detector of '%s' failed on Ray: %s", job.label, message)
    for plan in job.plans:
        plan.error = message
    progress.object_done(job.label, "failed", seconds)


def _cache(job: _Job, files: dict[str, Any]) -> Any:
    """Write a job's detector into the driver's cache (its plans share one fingerprint)."""
    from lfd_nemo.detector import Detector

    with tempfile.TemporaryDirectory(prefix="lfd-nemo-ray-") as tmp:
        pt = Path(tmp) / "detector.pt"
        pt.write_bytes(files["pt"])
        pt.with_suffix(".json").write_bytes(files["json"])
        det = Detector.load(pt)
    return cache_detector(det, job.plan)


# --------------------------------------------------------------------------------------------
# videos to the workers


def _video_ref(ray: Any, path: Path, mode: str, shipped: dict[Path, Any]) -> dict[str, Any]:
    """What a worker needs to find a video: its path and digest, and its bytes in `store`."""
    from lfd_nemo.video import file_digest

    ref: dict[str, Any] = {
        "path": str(path.resolve()),
        "digest": file_digest(path),
        "is_dir": path.is_dir(),
        "data": None,
    }
    if mode == "store":
        if path not in shipped:
            shipped[path] = ray.put(_read_video(path))
        ref["data"] = shipped[path]
    return ref


def _read_video(path: Path) -> dict[str, bytes]:
    """A video file's bytes, or a frame folder's files (``{name: bytes}``)."""
    if path.is_dir():
        return {f.name: f.read_bytes() for f in sorted(path.iterdir()) if f.is_file()}
    return {path.name: path.read_bytes()}


def _worker_video(ray: Any, ref: dict[str, Any], tmp: Path, k: int) -> Path:
    """Inside the worker: the video at the driver's path (checked), or written from bytes."""
    from lfd_nemo.video import file_digest

    if ref["data"] is None:
        p = Path(ref["path"])
        if not p.exists() or file_digest(p) != ref["digest"]:
            raise InputError(
                f"video '{p}' is not on Ray node {socket.gethostname()} or differs there: "
                f"the cluster does not share storage, run with --ray-videos store"
            )
        return p
    files = ray.get(ref["data"])
    folder = tmp / f"video_{k}"
    folder.mkdir()
    for name, data in files.items():
        (folder / name).write_bytes(data)
    return folder if ref["is_dir"] else folder / next(iter(files))


def _train_job(config: dict[str, Any], videos: list[dict[str, Any]], threads: int) -> dict:
    """A Ray task: train one detector; return its saved files (the driver caches them)."""
    import ray

    from lfd_nemo.train import train_detector
    from lfd_nemo.train_config import TrainConfig

    set_threads(threads)
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="lfd-nemo-job-") as tmp:
        paths = [_worker_video(ray, v, Path(tmp), k) for k, v in enumerate(videos)]
        det = train_detector(paths[0], paths[1:], TrainConfig.from_dict(config))
        if det.metadata.get("interrupted"):
            raise RuntimeError("training was interrupted in the worker")
        out = Path(tmp) / "detector.pt"
        det.save(out)
        return {
            "pt": out.read_bytes(),
            "json": out.with_suffix(".json").read_bytes(),
            "node": socket.gethostname(),
            "seconds": time.perf_counter() - t0,
        }


__all__ = ["jobs_for", "train_on_ray"]
