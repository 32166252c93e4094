"""Draw a goal spec over a demo frame: start and goal means, motion arrows, 3-sigma ellipses.

    python examples/goal_figure.py out/cow_top/goal.json -o docs/specs_cow_top.png

The backdrop is the last frame of the first demonstration in goal.json. Relevant objects get a
thick ellipse (the demos' 3-sigma goal ellipse) and an arrow from their mean start; the others
a thin marker. Uses OpenCV only.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cv2
import numpy as np

from lfd_nemo.spec import GoalSpec
from lfd_nemo.video import read_video
from lfd_nemo.viz import PALETTE, ellipse_points


def draw_goal(goal: GoalSpec, frame: np.ndarray, scale: int = 2) -> np.ndarray:
    """``(H*scale, W*scale, 3) uint8`` RGB figure of `goal` over `frame` (RGB)."""
    img = cv2.resize(frame, None, fx=scale, fy=scale, interpolation=cv2.INTER_CUBIC)

    def px(xy):  # demo pixels -> figure pixels (pixel centres scale about the corner)
        return tuple(int(round((v + 0.5) * scale - 0.5)) for v in xy)

    for i, (name, o) in enumerate(goal.objects.items()):
        color = PALETTE[i % len(PALETTE)]
        if o.goal is None:
            continue
        if o.relevant:
            pts = np.array([px(p) for p in ellipse_points(o.goal.mean, np.array(o.goal.cov))])
            cv2.polylines(img, [pts.reshape(-1, 1, 2)], True, color, 2, cv2.LINE_AA)
            if o.start is not None:
                cv2.arrowedLine(
                    img, px(o.start.mean), px(o.goal.mean), color, 2, cv2.LINE_AA, tipLength=0.08
                )
            cv2.circle(img, px(o.goal.mean), 4, (255, 255, 255), -1, cv2.LINE_AA)
            cv2.circle(img, px(o.goal.mean), 4, color, 2, cv2.LINE_AA)
        else:
            cv2.drawMarker(img, px(o.goal.mean), color, cv2.MARKER_TILTED_CROSS, 10, 2)
        label = f"{name} ({o.motion_px:.0f} px)" if o.motion_px is not None else name
        x, y = px(o.goal.mean)
        cv2.putText(
            img, label, (x + 8, y - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 3, cv2.LINE_AA
        )
        cv2.putText(
            img, label, (x + 8, y - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.5, color, 1, cv2.LINE_AA
        )
    return img


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("goal", type=Path)
    parser.add_argument("-o", "--output", type=Path, required=True, help="PNG to write")
    args = parser.parse_args(argv)
    goal = GoalSpec.load(args.goal)
    first = next(o for o in goal.objects.values() if o.demos)
    frame = read_video(first.demos[0].video).frames[-1]
    img = draw_goal(goal, frame)
    args.output.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(args.output), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
    print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
