from __future__ import annotations

import math

import numpy as np
import pytest

from lfd_nemo.detector import Detections
from lfd_nemo.goals import (
    DemoEnds,
    end_indices,
    goal_spec,
    locate_end,
    location_stats,
    never_detected,
    object_goal,
    outliers,
    pick_end,
)
from lfd_nemo.spec import EndDetection, FrameSize


def dets(xy, present, conf=None) -> Detections:
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    n = xy.shape[0]
    c = np.asarray(conf if conf is not None else np.linspace(1, 2, n), dtype=np.float32)
    return Detections(xy=xy, confidence=c, present=np.asarray(present, dtype=bool))


def found(x, y, frame=0, conf=1.0) -> EndDetection:
    return EndDetection(xy=(float(x), float(y)), confidence=conf, frame=frame)


MISSING = EndDetection(xy=None, confidence=None, frame=None, note="not detected")


@pytest.mark.parametrize(
    ("n", "end", "window", "expected"),
    [
        (100, "first", 3, [0, 1, 2]),
        (100, "last", 3, [99, 98, 97]),
        (2, "first", 15, [0, 1]),
        (2, "last", 15, [1, 0]),
        (1, "last", 15, [0]),
        (10, "last", 1, [9]),
    ],
)
def test_end_indices(n, end, window, expected):
    assert end_indices(n, end, window) == expected


def test_end_indices_rejects_bad_end():
    with pytest.raises(ValueError, match="first"):
        end_indices(10, "middle")


@pytest.mark.parametrize(
    ("present", "expected_frame", "has_note"),
    [
        ([True, True, True], 99, False),  # the end frame itself
        ([False, False, True], 97, True),  # nearest present frame, recorded
        ([False, True, True], 98, True),
    ],
)
def test_pick_end_uses_nearest_present_frame(present, expected_frame, has_note):
    d = dets([[1, 2], [3, 4], [5, 6]], present, conf=[0.5, 0.6, 0.7])
    e = pick_end(d, [99, 98, 97], "last")
    k = [99, 98, 97].index(expected_frame)
    assert e.frame == expected_frame
    assert e.xy == (float(d.xy[k, 0]), float(d.xy[k, 1]))
    assert e.confidence == pytest.approx(float(d.confidence[k]))
    assert (e.note is not None) == has_note
    if has_note:
        assert f"used frame {expected_frame}," in e.note and "last frame 99" in e.note


def test_pick_end_never_present_invents_nothing():
    e = pick_end(dets([[1, 2], [3, 4]], [False, False]), [0, 1], "first")
    assert e.xy is None and e.confidence is None and e.frame is None
    assert e.note == "not detected near the first frame (frames 0-1)"


def test_pick_end_length_mismatch():
    with pytest.raises(ValueError, match="2 detections for 3"):
        pick_end(dets([[1, 2], [3, 4]], [True, True]), [0, 1, 2], "first")


def test_locate_end_searches_window_only_when_needed():
    calls = []

    def detect(frames):
        calls.append(len(frames))
        # "present" only in frames whose pixel value is >= 2
        v = frames[:, 0, 0, 0].astype(float)
        return dets(np.stack([v, v], 1), v >= 2)

    frames = np.stack([np.full((4, 4, 3), v, np.uint8) for v in (5, 1, 7)])
    e = locate_end(detect, frames, [0, 1, 2], "first")
    assert e.frame == 0 and calls == [1]  # present at the end: one frame detected
    calls.clear()
    frames = np.stack([np.full((4, 4, 3), v, np.uint8) for v in (0, 1, 7)])
    e = locate_end(detect, frames, [0, 1, 2], "first")
    assert e.frame == 2 and e.xy == (7.0, 7.0) and calls == [1, 2]  # end, then the rest


@pytest.mark.parametrize(
    ("points", "mean", "std", "cov"),
    [
        ([[0, 0], [2, 0]], [1, 0], [1, 0], [[1, 0], [0, 0]]),
        ([[1, 1], [3, 3]], [2, 2], [1, 1], [[1, 1], [1, 1]]),
        ([[0, 0], [0, 4], [0, 8]], [0, 4], [0, math.sqrt(32 / 3)], [[0, 0], [0, 32 / 3]]),
        ([[5, 7]], [5, 7], [0, 0], [[0, 0], [0, 0]]),
        ([[0, 0], [2, 2], [2, 0], [0, 2]], [1, 1], [1, 1], [[1, 0], [0, 1]]),
    ],
)
def test_location_stats_hand_computed(points, mean, std, cov):
    m, s, c = location_stats(np.array(points, dtype=float))
    np.testing.assert_allclose(m, mean, atol=1e-12)
    np.testing.assert_allclose(s, std, atol=1e-12)
    np.testing.assert_allclose(c, cov, atol=1e-12)


def test_location_stats_needs_a_point():
    with pytest.raises(ValueError, match="at least one"):
        location_stats(np.zeros((0, 2)))


@pytest.mark.parametrize(
    ("demos", "motion", "relevant", "goal_mean", "goal_std"),
    [
        # two demos moved 10 px and 20 px: motion 15 >= 10 -> relevant
        ([((0, 0), (10, 0)), ((0, 0), (0, 20))], 15.0, True, (5.0, 10.0), (5.0, 10.0)),
        # 3-4-5 triangle moves, all ending at (3, 4)
        ([((0, 0), (3, 4)), ((6, 8), (3, 4))], 5.0, False, (3.0, 4.0), (0.0, 0.0)),
        # exactly the threshold counts as relevant (>=)
        ([((1, 1), (11, 1))], 10.0, True, (11.0, 1.0), (0.0, 0.0)),
    ],
)
def test_object_goal_statistics(demos, motion, relevant, goal_mean, goal_std):
    rows = [(f"d{i}.mp4", found(*a), found(*b)) for i, (a, b) in enumerate(demos)]
    g = object_goal(rows, relevance_px=10.0)
    assert g.motion_px == pytest.approx(motion)
    assert g.relevant is relevant
    assert g.goal.mean == pytest.approx(goal_mean)
    assert g.goal.std == pytest.approx(goal_std)
    assert g.goal.three_sigma == pytest.approx(tuple(3 * s for s in goal_std))
    assert g.goal.cov[0][0] == pytest.approx(goal_std[0] ** 2)
    assert len(g.demos) == len(demos) and g.notes == []


def test_object_goal_partial_and_missing_demos():
    rows = [
        ("a/d0.mp4", found(0, 0), found(10, 0)),
        ("a/d1.mp4", MISSING, found(20, 0)),  # start unknown: no motion from this demo
        ("a/d2.mp4", found(4, 4), MISSING),
    ]
    g = object_goal(rows, relevance_px=10.0)
    assert g.motion_px == pytest.approx(10.0)  # only d0 has both ends
    assert g.start.mean == pytest.approx((2.0, 2.0))
    assert g.goal.mean == pytest.approx((15.0, 0.0))
    assert g.demos[1].first.xy is None
    assert any(n.startswith("d1.mp4: not detected") for n in g.notes)
    assert not never_detected(g)


def test_outliers_robust_three_sigma():
    rng = np.random.default_rng(0)
    pts = np.array([100.0, 50.0]) + rng.normal(0, 3, (8, 2))  # a tight goal, 3 px noise
    pts[5] = (147, 50)  # one detector mistake, 47 px away
    assert outliers(pts, min_std_px=8.0).tolist() == [i == 5 for i in range(8)]
    assert not outliers(pts[:3], min_std_px=8.0).any()  # too few demos to tell
    pts[5] = (120, 50)  # 20 px: within 3 x the 8 px floor
    assert not outliers(pts, min_std_px=8.0).any()
    wide = np.array([100.0, 50.0]) + rng.normal(0, 40, (8, 2))  # a goal that varies a lot
    assert not outliers(wide, min_std_px=8.0).any()


def test_object_goal_leaves_an_outlier_out():
    ends = [(100, 50), (102, 51), (99, 49), (101, 52), (100, 48), (98, 50), (160, 80)]
    rows = [(f"d{i}.mp4", found(10, 10), found(*e)) for i, e in enumerate(ends)]
    g = object_goal(rows, relevance_px=10.0, min_std_px=8.0)
    assert [d.outlier for d in g.demos] == [False] * 6 + [True]
    assert g.goal.mean == pytest.approx(np.mean(ends[:6], axis=0))
    assert g.goal.std == pytest.approx(np.std(ends[:6], axis=0))
    inliers = [np.hypot(x - 10, y - 10) for x, y in ends[:6]]
    assert g.motion_px == pytest.approx(np.mean(inliers))
    assert any(n.startswith("d6.mp4: last location 6") for n in g.notes)  # ~66 px away
    plain = object_goal(rows, relevance_px=10.0)  # no floor given: the paper's plain mean
    assert not any(d.outlier for d in plain.demos)
    assert plain.goal.mean == pytest.approx(np.mean(ends, axis=0))


def test_an_object_left_where_it_was_is_no_outlier():
    """cow_top's cable: never moved, it ends wherever each demo's layout put it."""
    ends = [(100, 50), (102, 51), (99, 49), (101, 52), (100, 48), (98, 50), (230, 140)]
    rows = [(f"d{i}.mp4", found(*e), found(e[0] + 1, e[1])) for i, e in enumerate(ends)]
    g = object_goal(rows, relevance_px=10.0, min_std_px=8.0)
    assert not any(d.outlier for d in g.demos) and not g.notes
    assert not g.relevant


def test_object_goal_never_detected():
    g = object_goal([("d0.mp4", MISSING, MISSING), ("d1.mp4", MISSING, MISSING)], 10.0)
    assert g.start is None and g.goal is None and g.motion_px is None
    assert g.relevant is False
    assert never_detected(g)
    assert "never detected in any demonstration: no location" in g.notes


def test_goal_spec_over_demos():
    # Two "detectors" that read the object's location out of the frame's pixel values.
    calls = []

    def reader(channel):
        def detect(frames):
            calls.append(len(frames))
            xy = frames[:, 0, :2, channel].astype(float)  # (K, 2)
            return dets(xy, np.ones(len(frames), bool))

        return detect

    def frames_with(values):  # values: per frame (x_a, y_a, x_b, y_b)
        f = np.zeros((len(values), 2, 2, 3), np.uint8)
        for i, (xa, ya, xb, yb) in enumerate(values):
            f[i, 0, 0, 0], f[i, 0, 1, 0] = xa, ya
            f[i, 0, 0, 1], f[i, 0, 1, 1] = xb, yb
        return f

    demos = [
        DemoEnds("d0.mp4", frames_with([(0, 0, 5, 5)]), [0], frames_with([(30, 40, 5, 5)]), [9]),
        DemoEnds("d1.mp4", frames_with([(10, 0, 6, 5)]), [0], frames_with([(30, 44, 6, 6)]), [9]),
    ]
    spec = goal_spec("t", FrameSize(64, 48), 10.0, demos, {"a": reader(0), "b": reader(1)})
    assert spec.relevant_objects == ["a"]
    a, b = spec.objects["a"], spec.objects["b"]
    assert a.goal.mean == pytest.approx((30.0, 42.0))
    assert a.motion_px == pytest.approx((50.0 + math.hypot(20, 44)) / 2)
    assert b.motion_px == pytest.approx(0.5)
    assert a.demos[1].last.frame == 9
    assert calls == [4, 4]  # one batched call per object: 2 demos x (first, last)
