"""Rerun recording of an extract run (``recording.rrd``), written with the Rerun SDK.

The file carries its own layout (a blueprint, made active on open), so the answer is on screen
at once, whatever timeline the viewer starts on (`lfd_nemo.viz_layout`): the goal view over one
training panel per object and the summary on the left, every demonstration's first and last
frame in a grid on the right. Frames are static data, so frames and loss curves show together.
Labels are logged on their own points (``.../label``), placed so that none covers another.

Entities (2-D locations in original-frame pixels; Rerun draws pixel ``(i, j)`` over
``[i, i+1) x [j, j+1)``, so a pixel-centre location ``xy`` is logged at ``xy + 0.5``):

- ``/``: an `AnnotationContext`, one class per object (id = task order + 1), in its colour
  (`lfd_nemo.viz_colors`), used in every view.
- ``summary``: the summary table (markdown).
- ``goal/image``: the last frame of the first demonstration (JPEG). Under it, per relevant
  object, ``goal/image/<object>/three_sigma`` (3-sigma ellipse of the demos' last locations),
  ``.../success`` (the reward's success ellipse, where its floor makes it larger),
  ``.../demos`` (arrows from each demo's first to its last location), ``.../mean`` (goal
  mean) and ``.../label`` (the motion and the relevance threshold); per not-relevant object,
  ``goal/image/<object>/where`` (a small marker where it is in that frame) and a grey label.
  A goal relative to another object (issue 15) also gets ``.../relative_goal``: its 3-sigma
  ellipse of offsets drawn around the reference's detection in that frame; its label says
  ``goal relative to <reference>`` and sits there.
- ``demos/<demo>/first/image`` and ``demos/<demo>/last/image``: the end frames (JPEG). Under
  each, ``<object>``: the detection there, its ``label`` the object's name when present
  (confidence >= the detector's calibrated threshold) and ``<name> absent`` in grey when not;
  confidence, threshold and the spec's entry on hover; ``<object>/box`` when the detection has
  a box; ``<object>/used`` a ring where the spec found it instead (the fallback frame);
  in the last frame, ``<object>/relative_goal`` for a relative goal: its 3-sigma ellipse
  around the reference's detection in that demo.
  ``heatmaps/<object>``: the detector's spatial-softmax map (PNG with alpha, at network size,
  scaled onto the frame), a semi-transparent layer one can hide.
- ``training/<object>/<term>``: every loss term (weighted, so they add up to ``total``), the
  validation loss and the kept checkpoint, on the ``step`` timeline of the kept restart.
"""

from __future__ import annotations

import logging
import os
import shlex
import subprocess
import sys
import threading
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np
import rerun as rr

from lfd_nemo.agreement import SELF_CHECK_FAILED
from lfd_nemo.fileio import OutputError, write_bytes_atomic
from lfd_nemo.goals import DemoEnds
from lfd_nemo.spec import EndDetection, GoalSpec, RewardSpec
from lfd_nemo.viz_colors import ABSENT, RGB, object_colors, patch_pixels
from lfd_nemo.viz_layout import (
    DEMO_VIEW_PX,
    ENDS,
    GOAL_VIEW_PX,
    demo_names,
    layout,
    place_labels,
    training_curves,
)

if TYPE_CHECKING:
    from lfd_nemo.detector import Detections

logger = logging.getLogger(__name__)

APP_ID = "lfd-nemo"
JPEG_QUALITY = 85  # a 320x240 frame is ~15 kB
HEATMAP_NATS = 12.0  # a heatmap shows log p over its top this many nats (softmax maps are peaky)
HEATMAP_ALPHA = 0.45  # opacity of a heatmap's peak
# Loss terms: one colour each, the same in every object's panel.
TERM_COLORS: dict[str, RGB] = {
    "variation": (86, 180, 233),
    "slowness": (0, 158, 115),
    "presence": (204, 121, 167),
    "total": (190, 190, 190),
    "validation": (240, 228, 66),
    "kept": (230, 60, 0),
}
OTHER_TERM_COLORS: list[RGB] = [(230, 159, 0), (0, 114, 178), (255, 255, 255)]


@dataclass(frozen=True)
class DetectorRecord:
    """What the recording shows of one object's detector (plain data: viz never runs a network).

    Attributes:
        threshold: The calibrated presence threshold on `Detections.confidence`.
        metadata: The detector's metadata; the recording reads ``losses`` (term -> per-step
            values of the kept restart), ``val_losses`` (``[[step, value], ...]``),
            ``best_step``, ``best_restart``, ``restarts`` and ``config`` (the ``w_<term>``
            weights), each when present.
        ends: `Detections` of every demo's first frame, then every demo's last frame
            (``2 D`` rows, demos in order), in original pixels; a ``box`` attribute
            (``(2 D, 4)`` ``[x0, y0, x1, y1]`` px) is drawn when it is not None. None: no
            detections to draw.
        heatmaps: ``(2 D, h, w)`` float32 spatial-softmax probabilities at the network's input
            size, same rows as `ends`; None: no heatmaps.
    """

    threshold: float
    metadata: Mapping[str, Any]
    ends: Detections | None = None
    heatmaps: np.ndarray | None = None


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


def _entity(name: str) -> str:
    return rr.escape_entity_path_part(name)


def _px(xy: Sequence[float] | np.ndarray) -> np.ndarray:
    """Pixel-centre locations -> Rerun's 2-D space (pixel ``(i, j)`` spans ``[i, i+1)``)."""
    return np.asarray(xy, dtype=np.float64) + 0.5


def _jpeg(frame: np.ndarray) -> rr.EncodedImage:
    return rr.Image(np.ascontiguousarray(frame), color_model="RGB").compress(JPEG_QUALITY)


def write_recording(
    path: str | Path,
    goal: GoalSpec,
    demos: Sequence[DemoEnds],
    *,
    reward: RewardSpec | None = None,
    detectors: Mapping[str, DetectorRecord] | None = None,
    summary: str | None = None,
) -> Path:
    """Write the run's Rerun recording, with its blueprint, atomically.

    Args:
        path: Output ``.rrd`` file.
        goal: The goal spec (detections, statistics, relevance).
        demos: The demo end frames, in the order of each object's ``demos`` list.
        reward: The reward spec, for the success ellipses.
        detectors: Object -> what to show of its detector (end-frame detections, heatmaps,
            training curves); objects missing here get their goal and an empty panel.
        summary: Markdown summary shown as a text document.

    Returns:
        The path written.
    """
    out = Path(path)
    detectors = detectors or {}
    names = list(goal.objects)
    colors = goal_colors(goal, [d.first_frames[0] for d in demos])
    blueprint = layout(goal, demos, {n: d.metadata for n, d in detectors.items()})
    rec = rr.RecordingStream(APP_ID, recording_id=f"{APP_ID}-{goal.task}")
    memory = rec.memory_recording()
    # In the file, active as well as default: a viewer that remembers another layout for
    # this app id still opens on this one (`--spawn` and the web viewer alike).
    rec.send_blueprint(blueprint, make_active=True, make_default=True)
    context = [(i + 1, n, colors[n]) for i, n in enumerate(names)]
    rec.log("/", rr.AnnotationContext(context), static=True)
    if summary:
        rec.log("summary", rr.TextDocument(summary, media_type=rr.MediaType.MARKDOWN), static=True)
    _log_demos(rec, goal, demos, detectors, colors)
    _log_goal(rec, goal, demos, reward, colors)
    for n in names:
        if n in detectors:
            _log_training(rec, n, detectors[n].metadata)
    save_recording(memory, rec, out)
    logger.debug("wrote %s (%.1f MB)", out, out.stat().st_size / 1e6)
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


def goal_colors(goal: GoalSpec, first_frames: Sequence[np.ndarray]) -> dict[str, RGB]:
    """Object -> its colour in the recording (and in any figure that wants the same).

    Args:
        goal: The goal spec; its first-frame detections say where each object is.
        first_frames: ``(H, W, 3) uint8`` RGB first frame of each demo, in the spec's order.

    Returns:
        `lfd_nemo.viz_colors.object_colors` of the pixels around every detection made in a
        demo's very first frame (not a fallback frame: that is the frame given).
    """
    pixels = {}
    for n, o in goal.objects.items():
        patches = [
            patch_pixels(f, e.first.xy)
            for f, e in zip(first_frames, o.demos, strict=False)
            if e.first.xy is not None and e.first.frame == 0
        ]
        pixels[n] = np.concatenate(patches) if patches else np.zeros((0, 3), np.uint8)
    return object_colors(list(goal.objects), pixels)


# --------------------------------------------------------------------------------------------
# demonstrations


def _log_demos(
    rec: rr.RecordingStream,
    goal: GoalSpec,
    demos: Sequence[DemoEnds],
    detectors: Mapping[str, DetectorRecord],
    colors: Mapping[str, RGB],
) -> None:
    names = list(goal.objects)
    entity = demo_names([d.video for d in demos])
    for i, d in enumerate(demos):
        for k, end in enumerate(ENDS):
            frames = d.first_frames if end == "first" else d.last_frames
            indices = d.first_indices if end == "first" else d.last_indices
            base = f"demos/{entity[i]}/{end}/image"
            rec.log(base, _jpeg(frames[0]), static=True)
            row = k * len(demos) + i  # DetectorRecord rows: every first frame, then every last
            labels = []  # (entity, class id, anchor, text, colour)
            for c, n in enumerate(names):
                det = detectors.get(n)
                o = goal.objects[n]
                entry = getattr(o.demos[i], end) if i < len(o.demos) else None
                ent = f"{base}/{_entity(n)}"
                if det is not None and det.ends is not None:
                    xy, text, color = _log_detection(rec, ent, n, c + 1, det, row, entry, colors[n])
                    labels.append((f"{ent}/label", c + 1, xy, text, color))
                if entry is not None and entry.xy is not None and entry.frame != indices[0]:
                    # the spec found it in a fallback frame near the end: where, as a ring
                    rec.log(
                        f"{ent}/used",
                        rr.Ellipses2D(
                            centers=[_px(entry.xy)],
                            half_sizes=[(7.0, 7.0)],
                            line_radii=1.0,
                            class_ids=[c + 1],
                            show_labels=False,
                        ),
                        rr.AnyValues(used_frame=[int(entry.frame)], note=[entry.note or ""]),
                        static=True,
                    )
                if end == "last":
                    _log_relative_goal(rec, f"{ent}/relative_goal", goal, n, i, c + 1)
                if det is not None and det.heatmaps is not None:
                    hm = det.heatmaps[row]
                    _log_heatmap(rec, f"{base}/heatmaps/{_entity(n)}", hm, frames[0], colors[n])
            size = (frames.shape[2], frames.shape[1])
            spots = place_labels(
                [a for _, _, a, _, _ in labels],
                [t for *_, t, _ in labels],
                size,
                DEMO_VIEW_PX / size[0],
            )
            for (ent, cls, anchor, text, color), spot in zip(labels, spots, strict=True):
                _log_label(rec, ent, anchor, spot, text, cls, color)


def relative_goal_centre(goal: GoalSpec, name: str, demo: int) -> tuple[float, float] | None:
    """Where a relative goal lies in demo `demo`'s last frame: the reference object's
    last location there plus the goal's mean offset (px); None for an image-frame goal or
    when the reference was not found there."""
    o = goal.objects[name]
    ref = o.relative_to
    if ref is None or o.relative_goal is None or demo >= len(goal.objects[ref].demos):
        return None
    at = goal.objects[ref].demos[demo].last.xy
    if at is None:
        return None
    m = o.relative_goal.mean
    return (at[0] + m[0], at[1] + m[1])


def _log_relative_goal(
    rec: rr.RecordingStream, ent: str, goal: GoalSpec, name: str, demo: int, class_id: int
) -> None:
    """A relative goal's 3-sigma ellipse around its reference's detection in one demo."""
    centre = relative_goal_centre(goal, name, demo)
    if centre is None:
        return
    rel = goal.objects[name].relative_goal
    assert rel is not None
    rec.log(
        ent,
        rr.LineStrips2D(
            [_px(ellipse_points(centre, np.array(rel.cov)))],
            radii=1.2,
            class_ids=[class_id],
            show_labels=False,
        ),
        rr.AnyValues(frame=[f"relative to {goal.objects[name].relative_to}"]),
        static=True,
    )


def _log_detection(
    rec: rr.RecordingStream,
    ent: str,
    name: str,
    class_id: int,
    det: DetectorRecord,
    row: int,
    entry: EndDetection | None,
    color: RGB,
) -> tuple[tuple[float, float], str, RGB]:
    """One object's detection in one end frame; returns where its label goes, the label
    (the name when present, ``<name> absent`` when not) and its colour (grey when absent)."""
    ends = det.ends
    assert ends is not None
    xy, conf = np.asarray(ends.xy[row], float), float(ends.confidence[row])
    present = bool(ends.present[row])
    hover = rr.AnyValues(
        confidence=[conf],
        threshold=[float(det.threshold)],
        present=[present],
        spec_frame=[-1 if entry is None or entry.frame is None else int(entry.frame)],
    )
    rec.log(
        ent,
        rr.Points2D(
            [_px(xy)],
            radii=4.0 if present else 2.5,
            colors=[color if present else ABSENT],
            class_ids=[class_id],
            show_labels=False,
        ),
        hover,
        static=True,
    )
    box = getattr(ends, "box", None)
    if box is not None and present:
        x0, y0, x1, y1 = (float(v) for v in np.asarray(box)[row])
        rec.log(
            f"{ent}/box",
            rr.Boxes2D(
                array=[x0, y0, x1 + 1.0, y1 + 1.0],  # pixel centres -> the pixels' outer edges
                array_format=rr.Box2DFormat.XYXY,
                class_ids=[class_id],
                radii=0.8,
                show_labels=False,
            ),
            static=True,
        )
    anchor = (float(xy[0]), float(xy[1]))
    return anchor, (name if present else f"{name} absent"), (color if present else ABSENT)


def _log_heatmap(
    rec: rr.RecordingStream, ent: str, heatmap: np.ndarray, frame: np.ndarray, color: RGB
) -> None:
    """A heatmap as an RGBA PNG in the object's colour, alpha from log p, scaled onto the frame."""
    h, w = heatmap.shape
    logp = np.log(np.maximum(np.asarray(heatmap, np.float64), 1e-30))
    level = np.clip((logp - logp.max() + HEATMAP_NATS) / HEATMAP_NATS, 0.0, 1.0)  # (h, w)
    rgba = np.empty((h, w, 4), np.uint8)
    rgba[..., :3] = color
    rgba[..., 3] = np.round(255 * HEATMAP_ALPHA * level**2).astype(np.uint8)
    ok, png = cv2.imencode(".png", cv2.cvtColor(rgba, cv2.COLOR_RGBA2BGRA))
    assert ok
    # The network's cell (j, i) covers frame pixels [j W/w, (j+1) W/w) (area resize), so a
    # plain scale maps the map onto the frame.
    H, W = frame.shape[:2]
    rec.log(ent, rr.Transform3D(scale=[W / w, H / h, 1.0]), static=True)
    rec.log(
        ent,
        rr.EncodedImage(
            contents=png.tobytes(),
            media_type="image/png",
            draw_order=-5.0,  # over the frame (-10), under every marker
            magnification_filter="Linear",
        ),
        static=True,
    )


# --------------------------------------------------------------------------------------------
# goal view


def _log_goal(
    rec: rr.RecordingStream,
    goal: GoalSpec,
    demos: Sequence[DemoEnds],
    reward: RewardSpec | None,
    colors: Mapping[str, RGB],
) -> None:
    if demos:
        rec.log("goal/image", _jpeg(demos[0].last_frames[0]), static=True)
    terms = {t.object: t for t in reward.terms} if reward is not None else {}
    labels: list[tuple[str, int, tuple[float, float], str, RGB]] = []  # ent, class, at, text, rgb
    for c, (n, o) in enumerate(goal.objects.items()):
        ent = f"goal/image/{_entity(n)}"
        motion = "?" if o.motion_px is None else f"{o.motion_px:.0f} px"
        # a detector off what moves in its own video: said where its locations are drawn
        doubt = (
            ", self-check failed" if any(m.startswith(SELF_CHECK_FAILED) for m in o.notes) else ""
        )
        if not o.relevant or o.goal is None:
            # Where it is in the backdrop (the first demo's last frame), small and grey: its
            # spread of placements is not a goal, so no ellipse.
            where = o.demos[0].last.xy if o.demos else None
            if where is None:
                continue
            rec.log(
                f"{ent}/where",
                rr.Points2D([_px(where)], radii=2.0, class_ids=[c + 1], show_labels=False),
                static=True,
            )
            labels.append((ent, c + 1, where, f"{n}: {motion}{doubt}", ABSENT))
            continue
        g = o.goal
        rec.log(
            f"{ent}/three_sigma",
            rr.LineStrips2D(
                [_px(ellipse_points(g.mean, np.array(g.cov)))],
                radii=1.5,
                class_ids=[c + 1],
                show_labels=False,
            ),
            static=True,
        )
        if n in terms and reward is not None and o.relative_to is None:
            t = terms[n]
            if not np.allclose(np.array(t.cov), np.array(g.cov), rtol=0.05, atol=1.0):
                rec.log(
                    f"{ent}/success",
                    rr.LineStrips2D(
                        [_px(ellipse_points(t.mean, np.array(t.cov), k=reward.sigma))],
                        radii=0.6,
                        class_ids=[c + 1],
                        show_labels=False,
                    ),
                    static=True,
                )
        pairs = [(e.first.xy, e.last.xy) for e in o.demos if not e.outlier]
        pairs = [(a, b) for a, b in pairs if a is not None and b is not None]
        if pairs:
            starts = np.array([a for a, _ in pairs])
            rec.log(
                f"{ent}/demos",
                rr.Arrows2D(
                    origins=_px(starts),
                    vectors=np.array([b for _, b in pairs]) - starts,
                    radii=0.6,
                    colors=[(*colors[n], 150)] * len(pairs),  # see-through: many overlap
                    class_ids=[c + 1] * len(pairs),
                    show_labels=False,
                ),
                static=True,
            )
        rec.log(
            f"{ent}/mean",
            rr.Points2D([_px(g.mean)], radii=3.5, class_ids=[c + 1], show_labels=False),
            static=True,
        )
        text = f"{n}: moved {motion} \u2265 {goal.relevance_px:g}"
        anchor = g.mean
        if o.relative_to is not None:
            # the goal is next to the reference: drawn around it in the backdrop (demo 0)
            _log_relative_goal(rec, f"{ent}/relative_goal", goal, n, 0, c + 1)
            anchor = relative_goal_centre(goal, n, 0) or g.mean
            text += f", goal relative to {o.relative_to}"
        labels.append((ent, c + 1, anchor, text + doubt, colors[n]))
    size = (goal.frame_size.width, goal.frame_size.height)
    spots = place_labels(
        [a for _, _, a, _, _ in labels], [t for *_, t, _ in labels], size, GOAL_VIEW_PX / size[0]
    )
    for (ent, cls, anchor, text, color), spot in zip(labels, spots, strict=True):
        _log_label(rec, f"{ent}/label", anchor, spot, text, cls, color)


def _log_label(
    rec: rr.RecordingStream,
    ent: str,
    anchor: Sequence[float],
    spot: Sequence[float],
    text: str,
    class_id: int,
    color: RGB,
) -> None:
    """A label at `spot` (from `place_labels`), with a thin line to its anchor if moved."""
    parts: list[Any] = [
        rr.Points2D(
            [_px(spot)],
            radii=0.01,
            colors=[color],
            labels=[text],
            class_ids=[class_id],
            show_labels=True,
        )
    ]
    if np.hypot(*np.subtract(anchor, spot)) > 0.5:
        parts.append(rr.LineStrips2D([_px([anchor, spot])], radii=0.4, colors=[(*color, 160)]))
    rec.log(ent, *parts, static=True)


# --------------------------------------------------------------------------------------------
# training panels


def _log_training(rec: rr.RecordingStream, name: str, metadata: Mapping[str, Any]) -> None:
    others = iter(OTHER_TERM_COLORS * 4)
    for term, (label, steps, values) in training_curves(metadata).items():
        ent = f"training/{_entity(name)}/{_entity(term)}"
        color = TERM_COLORS.get(term) or next(others)
        series_name = f"{name}: {label}"
        if term == "kept":
            style: Any = rr.SeriesPoints(
                colors=[color], names=[series_name], markers=["circle"], marker_sizes=[6.0]
            )
        elif term == "validation":
            rec.log(
                f"{ent}/points",
                rr.SeriesPoints(colors=[color], names=[series_name], marker_sizes=[2.5]),
                static=True,
            )
            rec.send_columns(
                f"{ent}/points",
                indexes=[rr.TimeColumn("step", sequence=steps)],
                columns=rr.Scalars.columns(scalars=values),
            )
            style = rr.SeriesLines(colors=[color], names=[series_name], widths=[2.0])
        else:
            style = rr.SeriesLines(colors=[color], names=[series_name], widths=[1.0])
        rec.log(ent, style, static=True)
        rec.send_columns(
            ent,
            indexes=[rr.TimeColumn("step", sequence=steps)],
            columns=rr.Scalars.columns(scalars=values),
        )


# --------------------------------------------------------------------------------------------
# reading back, opening


def recorded_entities(path: str | Path) -> set[str]:
    """Entity paths in an ``.rrd`` file, read back with the Rerun SDK (for tests and checks)."""
    from rerun.chunk import RrdReader

    return {c.entity_path for c in RrdReader(str(path)).stream().to_chunks()}


def recorded_views(path: str | Path) -> list[dict[str, str]]:
    """The views of an ``.rrd`` file's blueprint: ``kind`` (``2D``, ``TimeSeries``, ...),
    ``name`` and ``origin`` of each, read back with the Rerun SDK (for tests and checks)."""
    from rerun.chunk import RrdReader

    reader = RrdReader(str(path))
    views = []
    for store in reader.blueprints():
        for c in reader.stream(store=store).to_chunks():
            batch = c.to_record_batch()
            cols = {
                f.name: batch.column(f.name).to_pylist()
                for f in batch.schema
                if f.name.startswith("ViewBlueprint:")
            }
            kinds = cols.get("ViewBlueprint:class_identifier")
            if not kinds:
                continue
            names = cols.get("ViewBlueprint:display_name") or [[""]] * len(kinds)
            origins = cols.get("ViewBlueprint:space_origin") or [["/"]] * len(kinds)
            for k, n, o in zip(kinds, names, origins, strict=True):
                views.append({"kind": k[0], "name": n[0] if n else "", "origin": o[0] or "/"})
    return views


def no_display() -> str | None:
    """Why the native viewer cannot open a window here (None: it can): outside macOS and
    Windows it needs an X11 or Wayland display, and without one it exits with winit's
    error."""
    if sys.platform in ("darwin", "win32"):
        return None
    if any(os.environ.get(k) for k in ("DISPLAY", "WAYLAND_DISPLAY", "WAYLAND_SOCKET")):
        return None
    return "there is no display here (neither DISPLAY nor WAYLAND_DISPLAY is set)"


def open_viewer(path: str | Path) -> subprocess.Popen[Any] | None:
    """Open the Rerun viewer on a recording (``--spawn``); the layout comes with the file.
    Without a display (`no_display`) it says how to open the file instead; None."""
    why = no_display()
    if why is not None:
        quoted = shlex.quote(str(path))
        logger.warning(
            "--spawn: %s, so the viewer is not opened: open %s with 'rerun %s' on a machine "
            "with a display, or in a browser with 'rerun --serve-web %s'",
            why,
            path,
            quoted,
            quoted,
        )
        return None
    logger.info("opening the Rerun viewer on %s", path)
    return subprocess.Popen([sys.executable, "-m", "rerun", str(path)])
