"""Rerun recording of an extract run (``recording.rrd``), written with the Rerun SDK.

Entities (all 2-D locations in original-frame pixels, so they overlay the frames):

- ``summary``: the summary table (markdown text document, static).
- ``demos/<demo>/image`` and ``demos/<demo>/detections``: each demonstration's first and
  last frame (the frames actually used) with every object's detection, on the ``frame``
  timeline (frame index in that demo) and the ``demo`` timeline (demo number).
- ``goal/image``: the last frame of the first demonstration, as a backdrop (static).
- ``goal/<object>/mean``, ``goal/<object>/three_sigma``: goal mean and 3-sigma ellipse of
  the demos' final locations; ``goal/<object>/success``: the success ellipse of the reward
  (3 sigma with the floor); ``goal/<object>/motion``: arrow from start mean to goal mean.
  Labels say whether the object is relevant; relevant objects are drawn bright and thick.
- ``training/<object>/<loss>``: training loss curves on the ``step`` timeline.
"""

from __future__ import annotations

import logging
import subprocess
import sys
import threading
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr

from lfd_nemo.fileio import OutputError, write_bytes_atomic
from lfd_nemo.goals import DemoEnds
from lfd_nemo.spec import GoalSpec, RewardSpec

logger = logging.getLogger(__name__)

APP_ID = "lfd-nemo"
# One colour per object (RGB), cycled; chosen to read on a light table.
PALETTE = [
    (46, 160, 67),
    (148, 103, 189),
    (31, 119, 180),
    (214, 39, 40),
    (255, 127, 14),
    (23, 190, 207),
    (188, 189, 34),
    (227, 119, 194),
]


def ellipse_points(
    mean: Sequence[float], cov: np.ndarray, k: float = 3.0, n: int = 64
) -> np.ndarray:
    """Points of the k-sigma ellipse of a 2-D Gaussian.

    Args:
        mean: ``(2,)`` px.
        cov: ``(2, 2)`` px^2, symmetric positive semi-definite.
        k: Radius in standard deviations.
        n: Number of segments.

    Returns:
        ``(n + 1, 2)`` float64 px, closed (last point equals the first).
    """
    evals, evecs = np.linalg.eigh(0.5 * (np.asarray(cov, float) + np.asarray(cov, float).T))
    axes = evecs * np.sqrt(np.maximum(evals, 0.0))  # (2, 2): columns are semi-axes / k
    t = np.linspace(0.0, 2.0 * np.pi, n + 1)
    circle = np.stack([np.cos(t), np.sin(t)])  # (2, n+1)
    pts = np.asarray(mean, float)[:, None] + k * axes @ circle
    pts[:, -1] = pts[:, 0]
    return pts.T


def _color(i: int) -> tuple[int, int, int]:
    return PALETTE[i % len(PALETTE)]


def _entity(name: str) -> str:
    return rr.escape_entity_path_part(name)


def write_recording(
    path: str | Path,
    goal: GoalSpec,
    demos: Sequence[DemoEnds],
    *,
    reward: RewardSpec | None = None,
    losses: Mapping[str, Mapping[str, Sequence[float]]] | None = None,
    summary: str | None = None,
) -> Path:
    """Write the run's Rerun recording atomically.

    Args:
        path: Output ``.rrd`` file.
        goal: The goal spec (detections, statistics, relevance).
        demos: The demo end frames, in the order of each object's ``demos`` list.
        reward: The reward spec, for the success ellipses.
        losses: Object -> loss name -> per-step values (the detectors' training curves).
        summary: Markdown summary shown as a text document.

    Returns:
        The path written.
    """
    out = Path(path)
    rec = rr.RecordingStream(APP_ID, recording_id=f"{APP_ID}-{goal.task}")
    memory = rec.memory_recording()
    _log_all(rec, goal, demos, reward, losses or {}, summary)
    save_recording(memory, rec, out)
    logger.debug("wrote %s", out)
    return out


def save_recording(
    memory: rr.MemoryRecording, rec: rr.RecordingStream, path: str | Path, *, timeout: float = 60.0
) -> None:
    """Write what `rec` logged into its memory sink to `path`, atomically.

    The Rerun SDK's own file sink writes from a background thread that can block forever on
    a full disk; here the SDK only encodes into memory (within `timeout` seconds), and the
    bytes are written like every other output (`fileio.write_bytes_atomic`): a full disk or
    a read-only folder is a one-line `OutputError`, and no temporary file stays behind.

    Raises:
        OutputError: `path` cannot be written.
        InputError: `path` exists and is not a regular file.
        OutputError: Also when the SDK did not finish encoding within `timeout` seconds.
    """
    done: list[bytes] = []
    worker = threading.Thread(target=lambda: done.append(memory.drain_as_bytes()), daemon=True)
    worker.start()
    worker.join(timeout)
    rec.disconnect()
    if not done:
        raise OutputError(
            f"cannot write recording '{path}': the Rerun SDK did not finish encoding it within "
            f"{timeout:g} s; run again, or report this"
        )
    write_bytes_atomic(path, lambda fh: fh.write(done[0]), "recording")


def _log_all(
    rec: rr.RecordingStream,
    goal: GoalSpec,
    demos: Sequence[DemoEnds],
    reward: RewardSpec | None,
    losses: Mapping[str, Mapping[str, Sequence[float]]],
    summary: str | None,
) -> None:
    names = list(goal.objects)
    colors = {n: _color(i) for i, n in enumerate(names)}
    if summary:
        rec.log("summary", rr.TextDocument(summary, media_type=rr.MediaType.MARKDOWN), static=True)

    # Demonstrations: first/last frame with every object's detection, on a frame timeline.
    for i, d in enumerate(demos):
        stem = _entity(Path(d.video).stem)
        for end, frames, indices in (
            ("first", d.first_frames, d.first_indices),
            ("last", d.last_frames, d.last_indices),
        ):
            used = {}
            for n in names:
                e = (
                    getattr(goal.objects[n].demos[i], end)
                    if i < len(goal.objects[n].demos)
                    else None
                )
                if e is not None and e.frame is not None:
                    used[n] = e
            # Log each distinct frame that was used (the end frame, plus any fallback frames).
            frame_ids = sorted(
                {e.frame for e in used.values() if e.frame in indices} | {indices[0]}
            )
            for f in frame_ids:
                rec.set_time("demo", sequence=i)
                rec.set_time("frame", sequence=int(f))
                k = list(indices).index(f)
                rec.log(f"demos/{stem}/image", rr.Image(frames[k]))
                here = [n for n, e in used.items() if e.frame == f]
                if here:
                    rec.log(
                        f"demos/{stem}/detections",
                        rr.Points2D(
                            [used[n].xy for n in here],
                            radii=4.0,
                            colors=[colors[n] for n in here],
                            labels=[f"{n} ({end}, {used[n].confidence:.2f})" for n in here],
                        ),
                    )
                else:
                    rec.log(f"demos/{stem}/detections", rr.Clear(recursive=False))
    rec.reset_time()

    # Goal view: backdrop, per object goal mean, 3-sigma ellipse, success ellipse, motion.
    if demos:
        rec.log("goal/image", rr.Image(demos[0].last_frames[0]), static=True)
    terms = {t.object: t for t in reward.terms} if reward is not None else {}
    for n in names:
        o = goal.objects[n]
        ent = f"goal/{_entity(n)}"
        state = "relevant" if o.relevant else "not relevant"
        motion = "?" if o.motion_px is None else f"{o.motion_px:.1f} px"
        label = f"{n}: {state}, motion {motion}"
        radius = 2.0 if o.relevant else 0.8
        if o.goal is None:
            logger.debug("no goal for %s: nothing to draw", n)
            continue
        rec.log(
            f"{ent}/mean",
            rr.Points2D(
                [o.goal.mean], radii=5.0 if o.relevant else 3.0, colors=[colors[n]], labels=[label]
            ),
            static=True,
        )
        rec.log(
            f"{ent}/three_sigma",
            rr.LineStrips2D(
                [ellipse_points(o.goal.mean, np.array(o.goal.cov))],
                radii=radius,
                colors=[colors[n]],
            ),
            static=True,
        )
        if n in terms:
            t = terms[n]
            rec.log(
                f"{ent}/success",
                rr.LineStrips2D(
                    [ellipse_points(t.mean, np.array(t.cov), k=reward.sigma if reward else 3.0)],
                    radii=0.6,
                    colors=[(255, 255, 255)],
                    labels=[f"{n}: success region"],
                ),
                static=True,
            )
        if o.start is not None:
            rec.log(
                f"{ent}/motion",
                rr.Arrows2D(
                    origins=[o.start.mean],
                    vectors=[np.subtract(o.goal.mean, o.start.mean)],
                    radii=radius,
                    colors=[colors[n]],
                ),
                static=True,
            )

    # Training curves, one column per loss term.
    for n, curves in losses.items():
        for loss_name, values in curves.items():
            vals = np.asarray(values, dtype=np.float64)
            if vals.size == 0:
                continue
            rec.send_columns(
                f"training/{_entity(n)}/{_entity(loss_name)}",
                indexes=[rr.TimeColumn("step", sequence=np.arange(1, vals.size + 1))],
                columns=rr.Scalars.columns(scalars=vals),
            )


def recorded_entities(path: str | Path) -> set[str]:
    """Entity paths in an ``.rrd`` file, read back with the Rerun SDK (for tests and checks)."""
    from rerun.chunk import RrdReader

    return {c.entity_path for c in RrdReader(str(path)).stream().to_chunks()}


def open_viewer(path: str | Path) -> subprocess.Popen[Any]:
    """Open the Rerun viewer on a recording (``--spawn``); returns the viewer process."""
    logger.info("opening the Rerun viewer on %s", path)
    return subprocess.Popen([sys.executable, "-m", "rerun", str(path)])
