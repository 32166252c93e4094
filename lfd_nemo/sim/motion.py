"""Scripted hand motion: smooth paths and pick / carry / place actions, one frame at a time.

Every function here is a generator that yields the hand's target position (3,) m for each
video frame; the driver steps the `World` to it and renders. Actions read the world between
frames (where an object lies now) and grasp / release at the right frame. Paths are
Catmull-Rom splines through via points, timed by a minimum-jerk profile along their arc
length, so the hand starts and stops smoothly like a human hand.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence

import numpy as np

from lfd_nemo.sim.scene import FPS, RADIUS, REST_Z, TOP_Z, WORKSPACE_X, WORKSPACE_Y
from lfd_nemo.sim.world import World

Frames = Iterator[np.ndarray]

LIFT = 0.07  # m, how high a carried object is lifted above its resting height
# Where the hand waits out of view (m): towards the shoulder, beyond the right edge.
OUT_OF_VIEW = np.array([0.42, -0.18, 0.30])


def _catmull_rom(points: np.ndarray, samples: int = 24) -> np.ndarray:
    """(P, 3) control points -> (M, 3) dense points on the spline through all of them."""
    if len(points) == 2:
        t = np.linspace(0.0, 1.0, samples + 1)[:, None]
        return points[0] + t * (points[1] - points[0])
    ext = np.concatenate([2 * points[:1] - points[1:2], points, 2 * points[-1:] - points[-2:-1]])
    out = [points[:1]]
    t = np.linspace(0.0, 1.0, samples + 1)[1:, None]
    for i in range(1, len(ext) - 2):
        p0, p1, p2, p3 = ext[i - 1], ext[i], ext[i + 1], ext[i + 2]
        out.append(
            0.5
            * (
                2 * p1
                + (p2 - p0) * t
                + (2 * p0 - 5 * p1 + 4 * p2 - p3) * t**2
                + (3 * p1 - p0 - 3 * p2 + p3) * t**3
            )
        )
    return np.concatenate(out)


def travel(
    world: World, points: Sequence[np.ndarray], speed: float, min_time: float = 0.3
) -> Frames:
    """Move the hand from where it is through `points` (each (3,) m) at mean `speed` m/s."""
    ctrl = np.stack([world.hand_pos, *[np.asarray(p, float) for p in points]])
    curve = _catmull_rom(ctrl)
    seg = np.linalg.norm(np.diff(curve, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    length = float(s[-1])
    n = max(1, int(round(max(length / speed, min_time) * FPS)))
    for i in range(1, n + 1):
        u = i / n
        u = 10 * u**3 - 15 * u**4 + 6 * u**5  # minimum jerk: zero velocity at both ends
        target = np.array([np.interp(u * length, s, curve[:, k]) for k in range(3)])
        yield target


def hold(world: World, seconds: float) -> Frames:
    """Keep the hand still for `seconds`."""
    for _ in range(max(1, int(round(seconds * FPS)))):
        yield world.hand_pos.copy()


def grip_point(world: World, name: str) -> np.ndarray:
    """Hand position for grasping `name` where it lies: fingertips over its back edge."""
    obj = world.object_pos(name)
    back = 0.030 + 0.25 * RADIUS[name]  # m from the object's centre to the hand origin
    h = obj.copy()
    for _ in range(3):  # the hand's yaw depends on where it is
        h = obj + _along_hand(world, h, -back)
    h[2] = obj[2] + TOP_Z[name] - 0.004
    return h


def _along_hand(world: World, at: np.ndarray, dist: float) -> np.ndarray:
    q = world.hand_quat(at)
    yaw = 2 * np.arctan2(q[3], q[0])
    return np.array([np.cos(yaw) * dist, np.sin(yaw) * dist, 0.0])


def random_table_point(rng: np.random.Generator, margin: float = 0.0) -> np.ndarray:
    """A uniform (2,) table position inside the workspace, `margin` m from its border."""
    return np.array(
        [
            rng.uniform(WORKSPACE_X[0] + margin, WORKSPACE_X[1] - margin),
            rng.uniform(WORKSPACE_Y[0] + margin, WORKSPACE_Y[1] - margin),
        ]
    )


def _margin(a: str, b: str) -> float:
    """Extra clearance (m) between two objects: more next to a tall one, which would
    otherwise hide part of its neighbour from the slanted camera."""
    tall = REST_Z[a] + TOP_Z.get(a, 0.0) > 0.03 or REST_Z[b] + TOP_Z.get(b, 0.0) > 0.03
    return 0.035 if tall else 0.01


def free_spot(
    world: World,
    name: str,
    rng: np.random.Generator,
    keep_clear: Sequence[np.ndarray] = (),
    accept: object = None,
    tries: int = 500,
) -> np.ndarray:
    """A (2,) table position for `name` clear of every other object (and of `keep_clear`).

    Args:
        accept: optional predicate on the (2,) candidate (e.g. "outside the goal region").
    """
    names = [o for o in world.spec.objects if o != name]
    others = [world.object_pos(o)[:2] for o in names]
    radii = [RADIUS[o] for o in names]
    for _ in range(tries):
        p = random_table_point(rng, margin=RADIUS[name] * 0.6)
        if accept is not None and not accept(p):  # type: ignore[operator]
            continue
        apart = all(
            np.linalg.norm(p - q) >= RADIUS[name] + r + _margin(name, o)
            for q, r, o in zip(others, radii, names, strict=True)
        )
        if apart and all(
            np.linalg.norm(p - np.asarray(c)) >= RADIUS[name] + 0.06 for c in keep_clear
        ):
            return p
    raise RuntimeError(f"no free spot on the table for {name!r}")


def pick(
    world: World, name: str, rng: np.random.Generator, speed: float = 0.35, descent: float = 0.3
) -> Frames:
    """Reach `name` from above, descend (in `descent` s or more), and grasp it."""
    g = grip_point(world, name)
    above = g + np.array([0.0, 0.0, rng.uniform(0.05, 0.09)])
    yield from travel(world, [above], speed)
    yield from travel(world, [g], 0.2, min_time=descent)
    yield from hold(world, 0.07)
    world.grasp(name)


def carry_and_place(
    world: World,
    target_xy: np.ndarray,
    rng: np.random.Generator,
    vias: Sequence[np.ndarray] = (),
    speed: float = 0.30,
    descent: float = 0.3,
) -> Frames:
    """Lift the held object, carry it through `vias` ((2,) table m), put it at `target_xy`."""
    name = world.held
    assert name is not None, "carry_and_place needs a held object"
    z_carry = REST_Z[name] + LIFT * rng.uniform(0.85, 1.15)
    lift = world.hand_target_for(world.object_pos(name) + np.array([0.0, 0.0, LIFT * 0.5]))
    pts = [lift]
    for v in vias:
        pts.append(world.hand_target_for(np.array([v[0], v[1], z_carry])))
    pts.append(world.hand_target_for(np.array([target_xy[0], target_xy[1], z_carry])))
    yield from travel(world, pts, speed)
    down = world.hand_target_for(np.array([target_xy[0], target_xy[1], REST_Z[name] + 0.002]))
    yield from travel(world, [down], 0.2, min_time=descent)
    world.release()
    yield from hold(world, 0.07)
    yield from travel(world, [world.hand_pos + np.array([0.0, 0.0, 0.06])], 0.3, min_time=descent)


def wander(world: World, rng: np.random.Generator, seconds: float, speed: float = 0.25) -> Frames:
    """Move the empty hand around over the table for about `seconds`."""
    n = max(1, int(round(seconds * speed / 0.15)))
    pts = []
    for _ in range(n):
        p = random_table_point(rng)
        pts.append(np.array([p[0], p[1], rng.uniform(0.03, 0.16)]))
    yield from travel(world, pts, speed)


def fake_pick_place(world: World, rng: np.random.Generator, speed: float = 0.30) -> Frames:
    """The hand's motions of a pick and place without an object (for the hand-only video)."""
    a, b = random_table_point(rng), random_table_point(rng)
    za, zb = rng.uniform(0.008, 0.03), rng.uniform(0.008, 0.03)
    yield from travel(world, [np.array([a[0], a[1], za + 0.07])], speed)
    yield from travel(world, [np.array([a[0], a[1], za])], 0.2, min_time=0.3)
    yield from hold(world, 0.07)
    vias = [random_table_point(rng) for _ in range(rng.integers(0, 3))]
    pts = [np.array([a[0], a[1], za + 0.035])]
    pts += [np.array([v[0], v[1], 0.08]) for v in vias]
    pts.append(np.array([b[0], b[1], zb + 0.07]))
    yield from travel(world, pts, speed)
    yield from travel(world, [np.array([b[0], b[1], zb])], 0.2, min_time=0.3)
    yield from hold(world, 0.07)
    yield from travel(world, [world.hand_pos + np.array([0.0, 0.0, 0.06])], 0.25, min_time=0.3)


def withdraw(world: World, rng: np.random.Generator, speed: float = 0.35) -> Frames:
    """Take the hand out of view (towards the shoulder)."""
    out = OUT_OF_VIEW + rng.uniform(-0.03, 0.03, size=3)
    yield from travel(world, [out], speed)
