"""What happens in each bundled video: layouts and the hand's (or robot's) script.

A script takes a fresh `World` and a seeded generator, sets up the layout and returns the
per-frame hand targets (see `motion.py`). Everything is drawn from the generator, so a video
is a pure function of its seed.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from lfd_nemo.sim import motion
from lfd_nemo.sim.motion import Frames
from lfd_nemo.sim.scene import FPS, RADIUS
from lfd_nemo.sim.world import World

Script = Callable[[World, np.random.Generator], Frames]

COW_TARGET = np.array([0.0, 0.27])  # m on the table: the top centre of the image
COW_TARGET_SPREAD = 0.004  # m, std of a human's placement around it (about 1.5 px)
# The "all to the top left" arrangement: one slot per object (m on the table).
TOP_LEFT_SLOTS = {
    "cable": np.array([-0.265, 0.31]),
    "cow": np.array([-0.135, 0.31]),
    "cube": np.array([-0.030, 0.31]),
    "marker": np.array([-0.215, 0.175]),
    "phone": np.array([-0.085, 0.175]),
}
TOP_LEFT_SPREAD = 0.005  # m


def random_layout(world: World, rng: np.random.Generator, accept: object = None) -> None:
    """Place every object of the world at a random free spot with a random heading."""
    for name in world.spec.objects:  # park everything far away first
        world.place(name, (5.0 + 0.5 * len(name), 5.0), 0.0)
    for name in world.spec.objects:
        p = motion.free_spot(world, name, rng, accept=accept)
        world.place(name, (p[0], p[1]), rng.uniform(-np.pi, np.pi))
    world.settle(0.4)


def given_layout(
    world: World, rng: np.random.Generator, placed: dict[str, tuple[float, ...]]
) -> None:
    """Place the objects of `placed` (name -> ``(x, y)`` or ``(x, y, heading)``, m and rad on
    the table) there and every other object at a random free spot clear of them."""
    unknown = sorted(set(placed) - set(world.spec.objects))
    if unknown:
        raise ValueError(f"layout names objects not in the scene: {', '.join(unknown)}")
    for name in world.spec.objects:
        world.place(name, (5.0 + 0.5 * len(name), 5.0), 0.0)
    for name, pose in placed.items():
        heading = float(pose[2]) if len(pose) > 2 else 0.0
        world.place(name, (float(pose[0]), float(pose[1])), heading)
    for name in world.spec.objects:
        if name not in placed:
            p = motion.free_spot(world, name, rng)
            world.place(name, (p[0], p[1]), rng.uniform(-np.pi, np.pi))
    world.settle(0.4)


def _vias(rng: np.random.Generator, k_max: int) -> list[np.ndarray]:
    return [motion.random_table_point(rng, 0.03) for _ in range(int(rng.integers(0, k_max + 1)))]


def object_video(seconds: float) -> Script:
    """One object alone, picked up, carried along smooth paths and put down, over and over;
    between carries the hand moves on empty-handed or leaves the view for a moment."""

    def script(world: World, rng: np.random.Generator) -> Frames:
        (name,) = world.spec.objects
        random_layout(world, rng)
        n_total = int(seconds * FPS)
        n = 0

        def count(frames: Frames) -> Frames:
            nonlocal n
            for f in frames:
                n += 1
                yield f

        yield from count(motion.hold(world, 0.5))
        while n < n_total - 3 * FPS:
            yield from count(motion.pick(world, name, rng, speed=rng.uniform(0.25, 0.4)))
            target = motion.free_spot(world, name, rng)
            yield from count(
                motion.carry_and_place(
                    world, target, rng, _vias(rng, 3), speed=rng.uniform(0.18, 0.32)
                )
            )
            r = rng.uniform()
            if r < 0.45:
                yield from count(motion.wander(world, rng, rng.uniform(0.8, 3.0)))
            elif r < 0.6:
                yield from count(motion.withdraw(world, rng))
                yield from count(motion.hold(world, rng.uniform(0.3, 1.2)))
        yield from count(motion.withdraw(world, rng))
        yield from count(motion.hold(world, 0.5))

    return script


def hand_only_video(seconds: float) -> Script:
    """The hand alone: the same reaching, carrying-like and wandering motions, no object."""

    def script(world: World, rng: np.random.Generator) -> Frames:
        n_total = int(seconds * FPS)
        n = 0
        yield from motion.hold(world, 0.5)
        n += int(0.5 * FPS)
        while n < n_total - 3 * FPS:
            r = rng.uniform()
            if r < 0.55:
                frames = motion.fake_pick_place(world, rng, speed=rng.uniform(0.2, 0.35))
            elif r < 0.85:
                frames = motion.wander(world, rng, rng.uniform(1.0, 3.0))
            else:
                frames = motion.withdraw(world, rng)
            for f in frames:
                n += 1
                yield f
        yield from motion.withdraw(world, rng)
        yield from motion.hold(world, 0.5)

    return script


def rearrange_video(seconds: float) -> Script:
    """All five objects; the hand picks a random one and puts it somewhere free, repeatedly."""

    def script(world: World, rng: np.random.Generator) -> Frames:
        random_layout(world, rng)
        n_total = int(seconds * FPS)
        n = 0
        last = None
        yield from motion.hold(world, 0.5)
        while n < n_total - 3 * FPS:
            name = str(rng.choice([o for o in world.spec.objects if o != last]))
            last = name
            target = motion.free_spot(world, name, rng)
            frames = [
                motion.pick(world, name, rng, speed=rng.uniform(0.3, 0.45)),
                motion.carry_and_place(
                    world, target, rng, _vias(rng, 1), speed=rng.uniform(0.22, 0.35)
                ),
            ]
            if rng.uniform() < 0.25:
                frames.append(motion.wander(world, rng, rng.uniform(0.5, 1.5)))
            for fr in frames:
                for f in fr:
                    n += 1
                    yield f
        yield from motion.withdraw(world, rng)
        yield from motion.hold(world, 0.5)

    return script


def cow_top_demo() -> Script:
    """Demonstration: move the cow to the top centre of the table; nothing else moves."""

    def script(world: World, rng: np.random.Generator) -> Frames:
        def ok(p: np.ndarray) -> bool:
            return bool(np.linalg.norm(p - COW_TARGET) > 0.11)

        for name in world.spec.objects:
            world.place(name, (5.0 + 0.5 * len(name), 5.0), 0.0)
        # the cow first, well away from the target; then the rest, leaving the target free
        p = motion.free_spot(
            world, "cow", rng, accept=lambda q: np.linalg.norm(q - COW_TARGET) > 0.16
        )
        world.place("cow", (p[0], p[1]), rng.uniform(-np.pi, np.pi))
        for name in world.spec.objects:
            if name != "cow":
                q = motion.free_spot(world, name, rng, keep_clear=[COW_TARGET], accept=ok)
                world.place(name, (q[0], q[1]), rng.uniform(-np.pi, np.pi))
        world.settle(0.4)
        target = COW_TARGET + rng.normal(0.0, COW_TARGET_SPREAD, size=2)
        yield from motion.hold(world, rng.uniform(0.5, 0.9))
        yield from motion.pick(world, "cow", rng, speed=rng.uniform(0.25, 0.32), descent=0.4)
        yield from motion.carry_and_place(
            world, target, rng, _vias(rng, 1), speed=rng.uniform(0.2, 0.26), descent=0.4
        )
        yield from motion.withdraw(world, rng, speed=0.32)
        yield from motion.hold(world, rng.uniform(0.5, 0.9))

    return script


# The relational task: the cow goes this far to the right of the cube, wherever the cube is.
COW_RIGHT_OF_CUBE = np.array([0.12, 0.0])  # m on the table: the true relation
CUBE_REGION_X = (-0.21, 0.07)  # m, where the cube stands (room for the cow on its right)
CUBE_REGION_Y = (-0.08, 0.24)  # m


def cow_right_of_cube_demo() -> Script:
    """Demonstration: put the cow `COW_RIGHT_OF_CUBE` to the right of the cube; the cube
    stands somewhere else in every demo and is not moved, nor is anything else."""

    def script(world: World, rng: np.random.Generator) -> Frames:
        for name in world.spec.objects:
            world.place(name, (5.0 + 0.5 * len(name), 5.0), 0.0)
        cube = np.array([rng.uniform(*CUBE_REGION_X), rng.uniform(*CUBE_REGION_Y)])
        world.place("cube", (cube[0], cube[1]), rng.uniform(-np.pi, np.pi))
        goal = cube + COW_RIGHT_OF_CUBE
        p = motion.free_spot(
            world, "cow", rng, keep_clear=[goal], accept=lambda q: np.linalg.norm(q - goal) > 0.16
        )
        world.place("cow", (p[0], p[1]), rng.uniform(-np.pi, np.pi))
        for name in world.spec.objects:
            if name not in ("cow", "cube"):
                q = motion.free_spot(world, name, rng, keep_clear=[goal])
                world.place(name, (q[0], q[1]), rng.uniform(-np.pi, np.pi))
        world.settle(0.4)
        target = goal + rng.normal(0.0, COW_TARGET_SPREAD, size=2)
        yield from motion.hold(world, rng.uniform(0.5, 0.9))
        yield from motion.pick(world, "cow", rng, speed=rng.uniform(0.25, 0.32), descent=0.4)
        yield from motion.carry_and_place(
            world, target, rng, _vias(rng, 1), speed=rng.uniform(0.2, 0.26), descent=0.4
        )
        yield from motion.withdraw(world, rng, speed=0.32)
        yield from motion.hold(world, rng.uniform(0.5, 0.9))

    return script


def _in_top_left(p: np.ndarray) -> bool:
    return bool(p[0] < 0.0 and p[1] > 0.12)


def all_top_left_demo() -> Script:
    """Demonstration: move all five objects to their places in the top-left region."""

    def script(world: World, rng: np.random.Generator) -> Frames:
        slots = {
            n: TOP_LEFT_SLOTS[n] + rng.normal(0, TOP_LEFT_SPREAD, 2) for n in world.spec.objects
        }

        def ok(p: np.ndarray) -> bool:  # start outside the goal region, slots left free
            far = all(np.linalg.norm(p - s) > 0.10 for s in slots.values())
            return far and not (p[0] < 0.03 and p[1] > 0.10)

        random_layout(world, rng, accept=ok)
        yield from motion.hold(world, rng.uniform(0.2, 0.4))
        order = list(rng.permutation(list(world.spec.objects)))
        for name in order:
            yield from motion.pick(world, str(name), rng, rng.uniform(0.55, 0.65), descent=0.2)
            yield from motion.carry_and_place(world, slots[str(name)], rng, (), 0.5, descent=0.2)
        yield from motion.withdraw(world, rng, speed=0.5)
        yield from motion.hold(world, rng.uniform(0.2, 0.4))

    return script


# ------------------------------------------------------------------------------- bin scene
BIN_CENTRE = np.array([0.0, 0.04])  # m
BIN_HALF = np.array([0.23, 0.18])  # m, inside half-extent (walls at +-0.24 / 0.19)


def bin_layout(world: World, rng: np.random.Generator) -> None:
    """Drop the objects at random free spots inside the bin."""
    for name in world.spec.objects:
        world.place(name, (5.0 + 0.5 * len(name), 5.0), 0.0)
    placed: list[tuple[np.ndarray, float]] = []
    for name in world.spec.objects:
        for _ in range(1000):
            lim = BIN_HALF - RADIUS[name] - 0.05  # on the flat floor, inside the ramps
            p = BIN_CENTRE + rng.uniform(-lim, lim)
            if all(np.linalg.norm(p - q) > RADIUS[name] + r + 0.01 for q, r in placed):
                break
        placed.append((p, RADIUS[name]))
        world.place(name, (p[0], p[1] + 0.0), rng.uniform(-np.pi, np.pi))
    world.settle(0.5)


def bin_sweep_video(seconds: float) -> Script:
    """The robot's open-loop sweep: circles of slowly drifting centre, radius and height,
    pushing the objects through the bin (and sometimes passing over them)."""

    def script(world: World, rng: np.random.Generator) -> Frames:
        bin_layout(world, rng)
        n = int(seconds * FPS)
        t = np.arange(n) / FPS
        ph = rng.uniform(0, 2 * np.pi, size=6)
        period = rng.uniform(4.0, 6.0)  # s per circle
        theta = 2 * np.pi * t / period + ph[0]
        cx = BIN_CENTRE[0] + 0.10 * np.sin(2 * np.pi * t / 11.0 + ph[1])
        cy = BIN_CENTRE[1] + 0.07 * np.sin(2 * np.pi * t / 7.3 + ph[2])
        radius = 0.115 + 0.035 * np.sin(2 * np.pi * t / 13.0 + ph[3])
        # keep the gripper centre 4.5 cm off the walls (over the ramps at most)
        x_lim, y_lim = BIN_HALF - 0.045
        cx = np.clip(cx, BIN_CENTRE[0] - x_lim + radius, BIN_CENTRE[0] + x_lim - radius)
        cy = np.clip(cy, BIN_CENTRE[1] - y_lim + radius, BIN_CENTRE[1] + y_lim - radius)
        # mostly low (fingers in the objects' height), now and then lifted over them
        lift = np.clip(np.sin(2 * np.pi * t / 19.0 + ph[4]) * 2.0 - 1.2, 0.0, 1.0)
        # (z is the gripper origin; its fingers reach 1.5 cm below it: low pushes slide the
        # objects rather than tip them)
        z = 0.024 + 0.07 * lift + 0.006 * np.sin(2 * np.pi * t / 3.1 + ph[5])
        path = np.stack([cx + radius * np.cos(theta), cy + radius * np.sin(theta), z], axis=1)
        # enter from above the bin during the first second
        start = world.hand_pos.copy()
        for i in range(int(FPS)):
            u = (i + 1) / FPS
            u = 10 * u**3 - 15 * u**4 + 6 * u**5
            yield start + (path[0] - start) * u
        yield from path

    return script
