"""Draw a goal spec over a demo frame: per-demo motion, 3-sigma goal ellipses, relevance.

    python examples/goal_figure.py out/cow_top/goal.json -o docs/specs_cow_top.png

The backdrop is the last frame of the first demonstration in goal.json. For a relevant object:
each demonstration's first (black dot) and last (white dot) detection joined by a thin line,
an arrow from the mean start to the goal mean, and the 3-sigma ellipse of the last locations
(the goal), labelled with the mean motion. A goal relative to another object (issue 15) is
drawn around that object's location in the backdrop (the image-frame ellipse thin, for
comparison). Every other object gets a small cross where it is
in the backdrop and a short grey label. One label per object, on a dark box so it reads on any
table; colours as in the Rerun recording (`lfd_nemo.viz.goal_colors`). Uses OpenCV only.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cv2
import numpy as np

from lfd_nemo.spec import GoalSpec
from lfd_nemo.video import read_frames, read_video
from lfd_nemo.viz import ellipse_points, goal_colors, relative_goal_centre

FONT = cv2.FONT_HERSHEY_SIMPLEX
GREY = (200, 200, 200)


class Labels:
    """Places text boxes so that none overlaps another (moves a box down until it is free)."""

    def __init__(self, img: np.ndarray, scale: float = 0.5) -> None:
        self.img, self.scale, self.boxes = img, scale, []

    def add(self, text: str, anchor: tuple[int, int], color: tuple[int, int, int]) -> None:
        (w, h), base = cv2.getTextSize(text, FONT, self.scale, 1)
        H, W = self.img.shape[:2]
        x = int(np.clip(anchor[0] + 12, 2, W - w - 8))
        step = h + base + 8
        box = None
        for k in (0, 1, -1, 2, -2, 3, -3, 4, -4, 5, -5, 6, -6):  # nearest free row first
            y = anchor[1] - h // 2 + k * step
            if y < 4 or y + h + base + 4 > H:
                continue
            box = [x - 3, y - 3, x + w + 3, y + h + base + 3]
            if not any(_overlap(box, b) for b in self.boxes):
                break
        if box is None:
            return
        self.boxes.append(box)
        overlay = self.img.copy()
        cv2.rectangle(overlay, (box[0], box[1]), (box[2], box[3]), (20, 20, 20), -1)
        cv2.addWeighted(overlay, 0.75, self.img, 0.25, 0, dst=self.img)
        org = (box[0] + 3, box[3] - base - 3)
        cv2.putText(self.img, text, org, FONT, self.scale, color, 1, cv2.LINE_AA)


def _overlap(a: list[int], b: list[int]) -> bool:
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]


def draw_goal(
    goal: GoalSpec, frame: np.ndarray, colors: dict[str, tuple[int, int, int]], scale: int = 2
) -> np.ndarray:
    """``(H*scale, W*scale, 3) uint8`` RGB figure of `goal` over `frame` (RGB)."""
    img = cv2.resize(frame, None, fx=scale, fy=scale, interpolation=cv2.INTER_CUBIC)

    def px(xy):  # demo pixels -> figure pixels (pixel centres scale about the corner)
        return tuple(int(round((v + 0.5) * scale - 0.5)) for v in xy)

    labels = []
    for name, o in goal.objects.items():
        color = tuple(int(c) for c in colors[name])
        if o.relevant and o.goal is not None:
            # As in the paper's Fig. 6: each demo's first -> last detection, then the goal.
            for d in o.demos:
                if d.first.xy is not None and d.last.xy is not None and not d.outlier:
                    cv2.line(img, px(d.first.xy), px(d.last.xy), color, 1, cv2.LINE_AA)
                    cv2.circle(img, px(d.first.xy), 3, (0, 0, 0), -1, cv2.LINE_AA)
                    cv2.circle(img, px(d.last.xy), 3, (255, 255, 255), -1, cv2.LINE_AA)
            mean, cov, width = o.goal.mean, np.array(o.goal.cov), 2
            text = f"{name}: moved {o.motion_px:.0f} px >= {goal.relevance_px:g} px"
            centre = relative_goal_centre(goal, name, 0)
            if centre is not None:  # relative: the image-frame ellipse thin, for comparison
                pts = np.array([px(p) for p in ellipse_points(mean, cov)])
                cv2.polylines(img, [pts.reshape(-1, 1, 2)], True, color, 1, cv2.LINE_AA)
                mean, cov = centre, np.array(o.relative_goal.cov)
                text += f", relative to {o.relative_to}"
            if o.start is not None:
                cv2.arrowedLine(
                    img, px(o.start.mean), px(mean), color, 2, cv2.LINE_AA, tipLength=0.08
                )
            pts = np.array([px(p) for p in ellipse_points(mean, cov)])
            cv2.polylines(img, [pts.reshape(-1, 1, 2)], True, color, width, cv2.LINE_AA)
            labels.append((text, px(mean), color))
        else:
            # Not relevant: where it is in the backdrop (the first demo's last frame).
            last = o.demos[0].last.xy if o.demos else None
            if last is None:
                continue
            cv2.drawMarker(img, px(last), color, cv2.MARKER_TILTED_CROSS, 10, 2, cv2.LINE_AA)
            motion = "?" if o.motion_px is None else f"{o.motion_px:.0f} px"
            labels.append((f"{name}: {motion}", px(last), GREY))
    placer = Labels(img)
    for text, anchor, color in labels:  # after every drawing, so no line crosses a label
        placer.add(text, anchor, color)
    return img


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("goal", type=Path)
    parser.add_argument("-o", "--output", type=Path, required=True, help="PNG to write")
    args = parser.parse_args(argv)
    goal = GoalSpec.load(args.goal)
    first = next(o for o in goal.objects.values() if o.demos)
    frame = read_video(first.demos[0].video).frames[-1]
    colors = goal_colors(goal, [read_frames(d.video, [0])[0] for d in first.demos])
    img = draw_goal(goal, frame, colors)
    args.output.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(args.output), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
    print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
