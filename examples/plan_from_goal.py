"""A planner-side client of goal.json: print a pick-and-place plan for the relevant objects.

    python examples/plan_from_goal.py out/cow_top/goal.json
    python examples/plan_from_goal.py out/cow_top/goal.json --frame scene.png

Each relevant object becomes one step ``pick OBJECT at FROM, place at TO``: TO is the goal
mean of the demonstrations (with its 3-sigma tolerance), FROM is where the object is now,
found by its detector (``detectors/<object>.pt`` next to goal.json) in ``--frame``, or, without
a frame, the mean start location of the demonstrations. Objects that are not relevant stay
where they are. All locations are pixels of the demo frames (x = column, y = row).

A goal relative to another object (``"frame": {"relative_to": "cube"}`` in goal.json) is
placed at that object's location plus the demonstrated offset: the reference is detected in
``--frame`` too (without a frame: its mean start), so the plan follows the cube wherever it
stands; the tolerance is that of the offset.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cv2

from lfd_nemo.errors import InputError
from lfd_nemo.spec import GoalSpec


def current_locations(goal_path: Path, frame_path: Path, goal: GoalSpec) -> dict[str, tuple]:
    """Object -> (x, y) px in the demo frame's pixels, or None when not detected."""
    from lfd_nemo.detector import Detector

    bgr = cv2.imread(str(frame_path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise InputError(f"frame '{frame_path}' cannot be read: give a .png or .jpg image")
    rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    h, w = rgb.shape[:2]
    sx, sy = goal.frame_size.width / w, goal.frame_size.height / h
    out = {}
    refs = [goal.objects[n].relative_to for n in goal.relevant_objects]
    for name in dict.fromkeys(goal.relevant_objects + [r for r in refs if r is not None]):
        det = Detector.load(goal_path.parent / "detectors" / f"{name}.pt").detect(rgb[None])
        x, y = det.xy[0]
        out[name] = ((x + 0.5) * sx - 0.5, (y + 0.5) * sy - 0.5) if det.present[0] else None
    return out


def plan(goal: GoalSpec, now: dict[str, tuple] | None = None) -> list[dict]:
    """One pick-and-place step per relevant object (task order)."""
    steps = []

    def where(name: str) -> tuple | None:
        if now is not None:
            return now.get(name)
        start = goal.objects[name].start
        return start.mean if start else None

    for name in goal.relevant_objects:
        o = goal.objects[name]
        source = "detected now" if now is not None else "mean start of the demos"
        frm = where(name)
        to, ref = o.goal.mean, o.relative_to
        if ref is not None:  # the reference's location now plus the demonstrated offset
            at, off = where(ref), o.relative_goal.mean
            to = None if at is None else (float(at[0] + off[0]), float(at[1] + off[1]))
        steps.append(
            {
                "object": name,
                "from": None if frm is None else (float(frm[0]), float(frm[1])),
                "from_source": source,
                "to": to,
                "tolerance": o.frame_goal.three_sigma,
                "relative_to": ref,
                "offset": None if ref is None else o.relative_goal.mean,
            }
        )
    return steps


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("goal", type=Path, help="goal.json written by lfd-nemo extract")
    parser.add_argument("--frame", type=Path, help="current camera image (default: demo starts)")
    args = parser.parse_args(argv)
    try:
        goal = GoalSpec.load(args.goal)
        now = current_locations(args.goal, args.frame, goal) if args.frame else None
    except InputError as err:
        print(f"plan_from_goal: error: {err}", file=sys.stderr)
        return 2
    size = f"{goal.frame_size.width}x{goal.frame_size.height}"
    print(f"Plan for task '{goal.task}' (pixels of the {size} camera frame):")
    steps = plan(goal, now)
    for i, s in enumerate(steps, 1):
        frm = "(not found)" if s["from"] is None else f"({s['from'][0]:.1f}, {s['from'][1]:.1f})"
        to, tol = s["to"], s["tolerance"]
        dest = "(reference not found)" if to is None else f"({to[0]:.1f}, {to[1]:.1f})"
        if s["relative_to"] is not None:
            off = s["offset"]
            dest += f" = {s['relative_to']} + ({off[0]:.1f}, {off[1]:.1f})"
        print(
            f"  {i}. pick {s['object']} at {frm} [{s['from_source']}] -> place at "
            f"{dest} +- ({tol[0]:.1f}, {tol[1]:.1f})"
        )
    if not steps:
        print("  nothing to do: no object is task-relevant")
    stay = [n for n, o in goal.objects.items() if not o.relevant]
    if stay:
        print(f"Leave in place: {', '.join(stay)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
