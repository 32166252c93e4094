"""Draw a goal spec over a demo frame: per-demo motion, 3-sigma goal ellipses, relevance.

    python examples/goal_figure.py out/cow_top/goal.json -o docs/specs_cow_top.png

The backdrop is the last frame of the first demonstration in goal.json. For a relevant object,
each demonstration's first (black) and last (white) detection joined by a line, and the 3-sigma
ellipse of the last ones (the goal); the others get a cross where they are in the backdrop,
labelled with their mean motion. Uses OpenCV only.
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
        if o.relevant and o.goal is not None:
            # As in the paper's Fig. 6: each demo's first -> last detection, then the goal.
            for d in o.demos:
                if d.first.xy is not None and d.last.xy is not None:
                    cv2.line(img, px(d.first.xy), px(d.last.xy), color, 1, cv2.LINE_AA)
                    cv2.circle(img, px(d.first.xy), 4, (0, 0, 0), -1, cv2.LINE_AA)
                    cv2.circle(img, px(d.last.xy), 4, (255, 255, 255), -1, cv2.LINE_AA)
            pts = np.array([px(p) for p in ellipse_points(o.goal.mean, np.array(o.goal.cov))])
            cv2.polylines(img, [pts.reshape(-1, 1, 2)], True, color, 2, cv2.LINE_AA)
            anchor = o.goal.mean
            label = f"{name}: relevant, {o.motion_px:.0f} px"
        else:
            # Not relevant: where it is in the backdrop (the first demo's last frame).
            last = o.demos[0].last.xy if o.demos else None
            if last is None:
                continue
            cv2.drawMarker(img, px(last), color, cv2.MARKER_TILTED_CROSS, 12, 2)
            anchor = last
            motion = "?" if o.motion_px is None else f"{o.motion_px:.0f} px"
            label = f"{name}: {motion}"
        x, y = px(anchor)
        for thickness, c in ((3, (0, 0, 0)), (1, color)):
            cv2.putText(
                img,
                label,
                (x + 10, y + 4),
                cv2.FONT_HERSHEY_SIMPLEX,
                0.45,
                c,
                thickness,
                cv2.LINE_AA,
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
