"""The recording's layout: the blueprint, where labels go, what the training panels plot.

`layout` arranges the views so that the answer is on screen at 1600x1000: the goal view over
the training panels (and the summary) on the left, every demonstration's first and last frame
in a grid on the right. Rerun draws labels where their point is and never moves them apart, so
`place_labels` does, for the views' sizes in that layout.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from lfd_nemo.goals import DemoEnds
from lfd_nemo.spec import GoalSpec

# Screen widths of the views in the default layout at 1600 px (labels are placed for them).
GOAL_VIEW_PX = 540
DEMO_VIEW_PX = 264
ENDS = ("first", "last")


def _entity(name: str) -> str:
    return rr.escape_entity_path_part(name)


def demo_name(video: str) -> str:
    """The entity name of a demonstration: its file's stem."""
    return _entity(Path(video).stem)


def demo_names(videos: list[str]) -> list[str]:
    """Entity names of the demonstrations, one each: the stem (`demo_name`), with its folder
    where stems repeat (``a/demo_01``, ``b/demo_01``; LeRobot episodes of two datasets), and
    a count where even that repeats (one episode seen by two cameras)."""
    names = [demo_name(v) for v in videos]
    names = [
        _entity(f"{Path(v).parent.name}_{Path(v).stem}") if names.count(n) > 1 else n
        for v, n in zip(videos, names, strict=True)
    ]
    seen: dict[str, int] = {}
    out = []
    for n in names:
        seen[n] = seen.get(n, 0) + 1
        out.append(n if names.count(n) == 1 else f"{n}_{seen[n]}")
    return out


LABEL_CHAR_PX = 7.0  # screen width of one character of a Rerun label
LABEL_PAD_PX = 12.0  # the label box's padding, screen px
LABEL_LINE_PX = 22.0  # screen height of a label box
LABEL_GAP_PX = 3.0  # from a point to the top of its label box, screen px


def label_box(point: Sequence[float], text: str, scale: float) -> tuple[float, float, float, float]:
    """The box ``(x0, y0, x1, y1)`` (frame px) that Rerun draws a point's label in: centred
    under the point, at a fixed size in screen pixels (`scale` screen px per frame px)."""
    w = (len(text) * LABEL_CHAR_PX + LABEL_PAD_PX) / scale
    top = point[1] + LABEL_GAP_PX / scale
    return (point[0] - w / 2, top, point[0] + w / 2, top + LABEL_LINE_PX / scale)


def place_labels(
    anchors: Sequence[Sequence[float]],
    texts: Sequence[str],
    frame_size: tuple[int, int],
    scale: float,
) -> list[tuple[float, float]]:
    """Where to put labels so that none covers another (Rerun does not move labels itself).

    Each label tries, in turn, the spot under its anchor (where Rerun puts it), beside it
    (the side away from the other anchors first), above it, then rows further out, and takes
    the first whose `label_box` overlaps no label placed so far and stays in the frame;
    failing all, the spot under its anchor.

    Args:
        anchors: ``(K, 2)`` px, what each label names.
        texts: The K labels.
        frame_size: ``(width, height)`` px.
        scale: Screen pixels per frame pixel in the view the labels are for.

    Returns:
        K points (px): a point there carrying the label shows it in that spot.
    """
    pts = np.asarray(anchors, dtype=np.float64).reshape(-1, 2)
    centre = pts.mean(axis=0) if len(pts) else np.zeros(2)
    W, H = frame_size
    placed: list[tuple[float, float, float, float]] = []
    out = []
    for (x, y), text in zip(pts, texts, strict=True):
        b = label_box((0.0, 0.0), text, scale)
        w, h, g = b[2] - b[0], b[3] - b[1], b[1]
        d = 6 / scale  # clearance from the anchor's dot
        side = [(x + d + w / 2, y - g - h / 2), (x - d - w / 2, y - g - h / 2)]
        if x < centre[0]:
            side.reverse()
        candidates = [(x, y), side[0], (x, y - 2 * g - h - d), side[1]]
        candidates += [(x, y + k * (h + g)) for k in (1, -2, 2, -3, 3)]
        candidates += [(px, py + k * (h + g)) for k in (1, -1, 2, -2) for px, py in side]
        free = []
        for c in candidates:
            box = label_box(c, text, scale)
            inside = box[0] >= 0 and box[2] <= W and box[1] >= 0 and box[3] <= H
            if inside and not any(_overlap(box, q) for q in placed):
                free.append(c)
                break
        spot = free[0] if free else candidates[0]
        placed.append(label_box(spot, text, scale))
        out.append((float(spot[0]), float(spot[1])))
    return out


def _overlap(a: Sequence[float], b: Sequence[float]) -> bool:
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]


def training_curves(metadata: Mapping[str, Any]) -> dict[str, tuple[str, np.ndarray, np.ndarray]]:
    """Term -> (series name, steps, values) of the kept restart; terms weighted as trained."""
    weights = metadata.get("config") or {}
    out: dict[str, tuple[str, np.ndarray, np.ndarray]] = {}
    for term, values in (metadata.get("losses") or {}).items():
        vals = np.asarray(values, dtype=np.float64)
        if vals.ndim != 1 or vals.size == 0:
            continue
        w = weights.get(f"w_{term}")
        label = term if not isinstance(w, (int, float)) else f"{w:g} x {term}"
        out[term] = (label, np.arange(1, vals.size + 1), vals * (w if label != term else 1.0))
    val = np.asarray(metadata.get("val_losses") or [], dtype=np.float64).reshape(-1, 2)
    val = val[np.isfinite(val[:, 1])]
    if len(val):
        out["validation"] = ("validation (total)", val[:, 0].astype(np.int64), val[:, 1])
        best = metadata.get("best_step")
        at = val[val[:, 0] == best] if best is not None else val[:0]
        if len(at):
            restart = metadata.get("best_restart")
            label = f"kept: step {int(best)}"
            label += f", restart {restart}" if restart is not None else ""
            out["kept"] = (label, at[:1, 0].astype(np.int64), at[:1, 1])
    return out


def training_title(name: str, metadata: Mapping[str, Any]) -> str:
    """A training panel's title: the object, and which restart and step were kept."""
    restarts = metadata.get("restarts")
    best, step = metadata.get("best_restart"), metadata.get("best_step")
    if best is None or step is None:
        return f"{name}: training"
    of = f" of {len(restarts)}" if isinstance(restarts, Mapping) else ""
    return f"{name}: kept restart {best}{of} at step {step}"


def _y_range(metadata: Mapping[str, Any]) -> tuple[float, float] | None:
    """0 to 1.5 times the 90th percentile: a few spikes (early steps, a bad minibatch) do not
    flatten the curves; zooming out shows them."""
    values = [v for _, _, v in training_curves(metadata).values()]
    if not values:
        return None
    v = np.concatenate(values)
    v = v[np.isfinite(v)]
    if not len(v):
        return None
    top = min(float(v.max()), 1.5 * float(np.percentile(v, 90)))
    return (0.0, 1.1 * top) if top > 0 else None


# --------------------------------------------------------------------------------------------
# layout


def layout(
    goal: GoalSpec, demos: Sequence[DemoEnds], metadata: Mapping[str, Mapping[str, Any]]
) -> rrb.Blueprint:
    """The recording's blueprint: goal + summary | demo grid | one training panel per object."""
    w, h = goal.frame_size.width, goal.frame_size.height
    bounds = rrb.VisualBounds2D(x_range=[0.0, float(w)], y_range=[0.0, float(h)])
    relevant = goal.relevant_objects
    goal_view = rrb.Spatial2DView(
        origin="goal",
        name=f"goal of {goal.task}: {', '.join(relevant) if relevant else 'no relevant object'}",
        visual_bounds=bounds,
    )
    views = []
    for stem in demo_names([d.video for d in demos]):
        for end in ENDS:
            views.append(
                rrb.Spatial2DView(
                    origin=f"demos/{stem}/{end}",
                    name=f"{stem} {end}",
                    visual_bounds=bounds,
                )
            )
    grid = rrb.Grid(*views, grid_columns=4 if len(demos) > 2 else 2, name="demonstrations")
    panels: list[rrb.View] = []
    for k, n in enumerate(goal.objects):
        meta = metadata.get(n, {})
        y = _y_range(meta)
        panels.append(
            rrb.TimeSeriesView(
                origin=f"training/{_entity(n)}",
                name=training_title(n, meta),
                axis_y=rrb.ScalarAxis(range=y, zoom_lock=False) if y else None,
                # Every panel colours the terms alike, so one legend says it for all; in
                # each panel a legend would cover the curves (hovering names every series).
                plot_legend=rrb.PlotLegend(corner="RightTop", visible=k == 0),
            )
        )
    panels.append(rrb.TextDocumentView(origin="summary", name="summary"))
    training = rrb.Grid(*panels, grid_columns=2, name="training")
    left = rrb.Vertical(goal_view, training, row_shares=[1, 1.15])
    return rrb.Blueprint(
        rrb.Horizontal(left, grid, column_shares=[1, 1.95]),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed", timeline="step"),
        auto_views=False,
    )
