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


def place_labels(
    anchors: Sequence[Sequence[float]],
    texts: Sequence[str],
    frame_size: tuple[int, int],
    scale: float,
    char_px: float = 6.5,
    line_px: float = 20.0,
) -> list[tuple[float, float]]:
    """Where to put labels so that none covers another (Rerun does not move labels itself).

    Rerun draws a point's label to the right of it, centred on it vertically, at a fixed
    size in screen pixels; in the default layout one frame pixel is `scale` screen pixels.
    Each label tries, in turn, the spots right of, left of, below and above its anchor (the
    side away from the other anchors first), then rows further out, and takes the first whose
    box overlaps no label placed so far and stays in the frame; failing all, the first spot.

    Args:
        anchors: ``(K, 2)`` px, what each label names.
        texts: The K labels.
        frame_size: ``(width, height)`` px.
        scale: Screen pixels per frame pixel.
        char_px: Screen width of one character (the label box's padding included).
        line_px: Screen height of a label box.

    Returns:
        K points (px) at which a point carrying the label puts it there.
    """
    pts = np.asarray(anchors, dtype=np.float64).reshape(-1, 2)
    centre = pts.mean(axis=0) if len(pts) else np.zeros(2)
    W, H = frame_size
    placed: list[tuple[float, float, float, float]] = []
    out = []
    for (x, y), text in zip(pts, texts, strict=True):
        w, h, d = (len(text) * char_px + 10) / scale, line_px / scale, 8 / scale
        right, left = [(x, y)], [(x - 2 * d - w, y)]
        rows = [(x - w / 2 - d, y + k * h) for k in (1, -1, 2, -2, 3, -3)]
        sides = right + left if x >= centre[0] else left + right
        candidates = sides + rows + [(px, py + k * h) for k in (1, -1, 2, -2) for px, py in sides]
        boxes = [(px + d, py - h / 2, px + d + w, py + h / 2) for px, py in candidates]
        free = [
            k
            for k, b in enumerate(boxes)
            if b[0] >= 0
            and b[2] <= W
            and b[1] >= 0
            and b[3] <= H
            and not any(_overlap(b, q) for q in placed)
        ]
        k = free[0] if free else 0
        placed.append(boxes[k])
        out.append(candidates[k])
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
    for d in demos:
        stem = demo_name(d.video)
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
