"""Goal frames (issue 15): the rule that keeps a goal in the image or puts it next to another
object, on synthetic per-demo locations (no detector)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from lfd_nemo.frames import (
    IMAGE,
    MIN_DEMOS_FOR_RELATION,
    RELATION_MARGIN,
    choose_frames,
    offsets,
    score,
)
from lfd_nemo.goals import object_goal
from lfd_nemo.spec import EndDetection, ObjectGoal

FLOOR = 8.0  # px, the reward's floor for 320x240 frames
RELEVANCE = 10.0


def _end(xy) -> EndDetection:
    if xy is None:
        return EndDetection(xy=None, confidence=None, frame=None, note="not detected")
    return EndDetection(xy=(float(xy[0]), float(xy[1])), confidence=1.0, frame=0)


def _goal(first: np.ndarray, last: np.ndarray, missing_last: tuple[int, ...] = ()) -> ObjectGoal:
    rows = [
        (f"demo_{i:02d}.mp4", _end(f), _end(None if i in missing_last else la))
        for i, (f, la) in enumerate(zip(first, last, strict=True))
    ]
    return object_goal(rows, RELEVANCE, FLOOR)


def _world(k: int, seed: int, relation: bool, cow_spread: float = 2.0) -> dict[str, ObjectGoal]:
    """Cow moved in every demo; cube and marker stand still at random places. With
    `relation`, the cow ends 50 px right of the cube; without, at a fixed image spot."""
    rng = np.random.default_rng(seed)
    cube = rng.uniform([40, 40], [260, 200], size=(k, 2))
    marker = rng.uniform([40, 40], [260, 200], size=(k, 2))
    end = (cube + [50.0, -5.0]) if relation else np.tile([160.0, 50.0], (k, 1))
    cow_last = end + rng.normal(0, cow_spread, size=(k, 2))
    cow_first = rng.uniform([40, 40], [260, 200], size=(k, 2))
    return {
        "cow": _goal(cow_first, cow_last),
        "cube": _goal(cube, cube),
        "marker": _goal(marker, marker),
    }


def test_score_is_the_floored_generalised_variance() -> None:
    pts = np.array([[0.0, 0.0], [20.0, 0.0], [0.0, 40.0], [20.0, 40.0]])  # std 10 x 20
    assert score(pts, 1.0) == pytest.approx(200.0)
    assert score(pts, 15.0) == pytest.approx(15.0 * 20.0)  # x floored
    assert score(np.zeros((5, 2)), FLOOR) == pytest.approx(FLOOR**2)


def test_relation_is_found_with_its_offset() -> None:
    objects = choose_frames(_world(8, 0, relation=True), FLOOR)
    cow = objects["cow"]
    assert cow.relative_to == "cube"
    assert cow.relative_goal is not None
    np.testing.assert_allclose(cow.relative_goal.mean, [50.0, -5.0], atol=2.0)
    assert cow.frame_goal is cow.relative_goal
    assert cow.goal is not None and cow.goal.std[0] > 30  # the image-frame goal stays, wide
    assert cow.frame_scores is not None and cow.frame_scores["cube"] == pytest.approx(FLOOR**2)
    assert "goal relative to cube" in cow.notes[-1]
    # not relevant: no frame decided, image frame
    assert objects["cube"].relative_to is None and objects["cube"].frame_scores is None


def test_image_goal_stays_in_the_image() -> None:
    cow = choose_frames(_world(8, 0, relation=False), FLOOR)["cow"]
    assert cow.relative_to is None and cow.relative_goal is None
    assert cow.frame_goal is cow.goal
    assert cow.frame_scores[IMAGE] == pytest.approx(FLOOR**2)  # under the floor: unbeatable


def test_everything_tight_stays_in_the_image() -> None:
    """all_top_left: every object ends at its slot, so every offset is as tight as the image
    locations: the floor makes them tie and the tie goes to the image."""
    rng = np.random.default_rng(1)
    k = 8
    objects = {
        n: _goal(rng.uniform(100, 300, (k, 2)), slot + rng.normal(0, 1.5, (k, 2)))
        for n, slot in {"a": [40.0, 40.0], "b": [90.0, 40.0], "c": [60.0, 80.0]}.items()
    }
    out = choose_frames(objects, FLOOR)
    assert all(o.relative_to is None for o in out.values())


@pytest.mark.parametrize("k", [MIN_DEMOS_FOR_RELATION - 1, 2, 1])
def test_too_few_demos_stay_in_the_image(k: int) -> None:
    cow = choose_frames(_world(k, 0, relation=True), FLOOR)["cow"]
    assert cow.relative_to is None
    assert list(cow.frame_scores) == [IMAGE]


def test_reference_missing_in_one_last_frame_is_no_reference() -> None:
    world = _world(8, 0, relation=True)
    cube = world["cube"]
    first = np.array([e.first.xy for e in cube.demos])
    world["cube"] = _goal(first, first, missing_last=(3,))
    assert offsets(world["cow"], world["cube"]) is None
    cow = choose_frames(world, FLOOR)["cow"]
    assert "cube" not in cow.frame_scores and cow.relative_to is None


def test_margin_is_needed() -> None:
    """A relation that tightens the goal by less than the margin is not taken."""
    rng = np.random.default_rng(3)
    k = 8
    cube = rng.uniform([40, 40], [260, 200], size=(k, 2))
    cow_last = 0.7 * cube + 0.3 * (cube + [50, 0]) + rng.normal(0, 20, (k, 2))
    world = {"cow": _goal(rng.uniform(0, 300, (k, 2)), cow_last), "cube": _goal(cube, cube)}
    s = choose_frames(world, FLOOR)["cow"].frame_scores
    chosen = choose_frames(world, FLOOR)["cow"].relative_to
    assert (chosen == "cube") == (s["cube"] * RELATION_MARGIN <= s[IMAGE])


def test_no_cycles_between_two_moved_objects() -> None:
    """The lid goes onto the box and both move: one goal becomes relative, not both."""
    rng = np.random.default_rng(4)
    k = 8
    box = rng.uniform([40, 40], [260, 200], size=(k, 2))
    lid = box + [0.0, -10.0] + rng.normal(0, 1.0, (k, 2))
    world = {
        "box": _goal(rng.uniform(0, 300, (k, 2)), box),
        "lid": _goal(rng.uniform(0, 300, (k, 2)), lid),
    }
    out = choose_frames(world, FLOOR)
    relative = {n: o.relative_to for n, o in out.items() if o.relative_to is not None}
    assert relative in ({"lid": "box"}, {"box": "lid"})


def test_independent_layouts_rarely_make_a_relation() -> None:
    """No relation in the data (the cow ends anywhere, independent of the others): over 200
    seeded worlds of 4-8 demos the rule invents one in under 5 % (benchmarks/relation_controls.py
    measures the rate on the bundled tasks' detections)."""
    false = 0
    trials = 0
    for seed in range(40):
        for k in range(4, 9):
            rng = np.random.default_rng(1000 + seed * 10 + k)
            pts = {n: rng.uniform([40, 40], [280, 200], size=(k, 2)) for n in ("cow", "a", "b")}
            world = {
                "cow": _goal(rng.uniform(0, 300, (k, 2)), pts["cow"]),
                "a": _goal(pts["a"], pts["a"]),
                "b": _goal(pts["b"], pts["b"]),
            }
            false += choose_frames(world, FLOOR)["cow"].relative_to is not None
            trials += 1
    assert trials == 200
    assert false / trials < 0.05, false


def test_a_decided_spec_is_decided_anew() -> None:
    """Frames chosen on a spec read back (or a subset of its demos) start from nothing."""
    decided = choose_frames(_world(8, 0, relation=True), FLOOR)
    cow = decided["cow"]
    shuffled = dict(decided)
    shuffled["cow"] = dataclasses.replace(cow, demos=cow.demos[1:] + cow.demos[:1])
    again = choose_frames(shuffled, FLOOR)["cow"]
    assert again.relative_to is None and again.relative_goal is None
    assert not any("relative to" in n for n in again.notes)
    assert choose_frames(decided, FLOOR)["cow"] == cow
