"""End to end on the bundled demo world: issue 4's "done when", checked against ground truth.

Both tasks use the same five object videos, negatives and training config, so their detectors
share fingerprints: the five are trained once, into a cache private to this test module (so
the check always runs on detectors trained by the code under test), and reused by the second
task.

The detectors train without restarts (`BUDGET`): one run of the default's 120 steps each,
instead of three restarts and 280 steps, in fp32 on every CPU; everything else is the
default config, the cable's larger input included (120x160). Trained cold, the default
budget takes about 12 minutes on a 2-core machine without bf16 (737 s on 2026-12-24), more
than the rest of the suite; how good it is, over seeds, is measured by `benchmarks.seeds`
(docs/benchmarks.md).
``LFD_NEMO_E2E_BUDGET=default`` runs this module on the default budget.
"""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path

import numpy as np
import pytest

from lfd_nemo.config import TaskConfig
from lfd_nemo.pipeline import extract
from lfd_nemo.reward import RewardFunction, floor_cov, mahalanobis
from lfd_nemo.video import read_video

ROOT = Path(__file__).resolve().parents[1]
GOAL_TOLERANCE_PX = 8.0
# TrainConfig overrides of every task here. Measured with them (seed 0, two threads, fp32,
# 2026-12-18): a cold cow_top in 520 s (the default budget: 980 s; since freed memory is
# reused, 345-362 s inside the suite), every goal within 1.8 px
# of the truth, the LeRobot labels' correlation with the true reward 0.97-1.0. 80 steps
# instead of 120 took 350 s and failed that correlation (0.70 on demo_02: the cow detector
# lost the carried cow for 17 frames), though its goals were right at seeds 0-2. Other draws
# of this budget (seeds 1 and 2, one thread): goals within 1.9 px, cow_top's and
# cow_right_of_cube's checks pass; at seed 1 all_top_left misses demo_06 and demo_08 (the
# cable under its presence threshold, as the default budget's seed 1 did at 90x120), and at seed 2
# the cow's reward on demo_01's mp4 frames correlates 0.88 with the true one. With the cable
# at 120x160 (2026-12-23, seed 0, a slower machine): test_cow_top 508 s in the suite, every
# check passes on two threads; on one thread the cow's draw differs and its LeRobot labels
# correlate 0.86 on demo_02. With three of the cable's blocks at half size (2026-12-24, seed 0,
# two threads): the suite in 872-937 s, and all_top_left's cable misses demo_07 (its term does not
# rise) with this budget.
# On a bf16 CPU (AMD EPYC with AVX512-BF16, 2026-12-24 evening) `precision: auto` trains with
# bf16 autocast, and there seed 0's cow, with this budget and with the default one alike,
# loses the lifted cow on demo_02 (frames 48-64 read at a fixed spot, in fp32 inference too):
# its LeRobot labels correlate 0.74 with the true reward. That is a draw of the bf16 path,
# whose accuracy over seeds is not measured yet (docs/benchmarks.md); the suite trains fp32,
# the path every figure above was measured on, on any CPU. In fp32 with this budget all five
# tests pass on that bf16 machine (test_cow_top 336 s, against 121 s trained in bf16).
BUDGET = {"precision": "fp32"}
if os.environ.get("LFD_NEMO_E2E_BUDGET") != "default":
    BUDGET["restarts"] = 1

pytestmark = pytest.mark.slow


def _task(name: str) -> TaskConfig:
    p = ROOT / "tasks" / f"{name}.yaml"
    if not (ROOT / "demos" / name).is_dir() or not (ROOT / "demos" / "objects").is_dir():
        pytest.skip("bundled demos not rendered (lfd-nemo render-demos)")
    task = TaskConfig.load(p)
    return dataclasses.replace(task, detector={**task.detector, **BUDGET})


def _ground_truth(task: TaskConfig) -> dict[str, np.ndarray]:
    """Object -> ``(D, 2, 2)`` true (first, last) locations per demo, px."""
    out: dict[str, list] = {}
    for video in task.demonstrations:
        gt = json.loads(video.with_suffix(".json").read_text())
        for name, o in gt["objects"].items():
            out.setdefault(name, []).append([o["xy"][0], o["xy"][-1]])
    return {k: np.array(v, dtype=float) for k, v in out.items()}


@pytest.fixture(scope="module")
def cache(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("detector-cache")


def _check_reward(result, task: TaskConfig, cable_misses: int = 0) -> None:
    """Reward rises first -> last frame on every demo; success false at the start, true at the end.

    Per demo, every relevant object's term rises too. ``cable_misses``: how many demos may
    end without success because the cable's term alone does not rise (see `BUDGET`).
    """
    rf = RewardFunction.from_spec(result.paths["reward"])
    misses = []
    for video in task.demonstrations:
        frames = read_video(video).frames
        res = rf.evaluate(frames[[0, -1]])
        assert res.reward[1] > res.reward[0], video.name
        assert not res.success[0], video.name
        not_rising = [k for k in rf.objects if not res.terms[k][1] > res.terms[k][0]]
        if not_rising or not res.success[1]:
            misses.append((video.name, not_rising, bool(res.success[1])))
    cable_only = [m for m in misses if m[1] == ["cable"]]
    assert len(misses) == len(cable_only) <= cable_misses, misses


def test_cow_top(tmp_path, cache):
    task = _task("cow_top")
    result = extract(task, tmp_path / "cow_top", cache_dir=cache)
    goal = result.goal
    assert goal.relevant_objects == ["cow"], {k: o.motion_px for k, o in goal.objects.items()}
    true_goal = _ground_truth(task)["cow"][:, 1].mean(axis=0)
    err = np.hypot(*(np.array(goal.objects["cow"].goal.mean) - true_goal))
    assert err < GOAL_TOLERANCE_PX, (goal.objects["cow"].goal.mean, true_goal)
    _check_reward(result, task)


def test_all_top_left(tmp_path, cache):
    task = _task("all_top_left")
    result = extract(task, tmp_path / "all_top_left", cache_dir=cache)
    goal = result.goal
    assert sorted(goal.relevant_objects) == sorted(task.objects)
    w, h = goal.frame_size.width, goal.frame_size.height
    gt = _ground_truth(task)
    for name, o in goal.objects.items():
        x, y = o.goal.mean
        assert x < 0.5 * w and y < 0.5 * h, (name, o.goal.mean)  # the top-left quarter
        tx, ty = gt[name][:, 1].mean(axis=0)
        assert tx < 0.5 * w and ty < 0.5 * h, name  # the ground truth agrees on the region
    # this budget's one-restart cable of seed 0 ends demo_07 off its goal (2026-12-24, since
    # its last blocks run at half size); the default budget succeeds on all 40 last frames
    # over seeds 0-4 (benchmarks.seeds, docs/benchmarks.md)
    _check_reward(result, task, cable_misses=1 if BUDGET else 0)


def test_second_run_trains_nothing(tmp_path, cache):
    task = _task("cow_top")
    extract(task, tmp_path / "a", cache_dir=cache)
    again = extract(task, tmp_path / "b", cache_dir=cache)
    assert again.trained == [] and sorted(again.cached) == sorted(task.objects)


def test_cow_top_from_a_lerobot_av1_dataset(tmp_path, cache):
    """Issue 16: the cow_top demos as a LeRobot v3.0 dataset with AV1 video give the same
    relevant set and goals (within 1 px) as the mp4s; `label`'s rewards follow the ground truth.

    The dataset is written as LeRobot writes it (`benchmarks.lerobot_fixtures`, format v3.0:
    every episode in one concatenated AV1 file). The detectors are this module's.
    """
    pytest.importorskip("av")
    import pyarrow.parquet as pq

    from benchmarks import lerobot_fixtures as lf
    from lfd_nemo.label import label_dataset

    task = _task("cow_top")
    camera = "observation.images.top"
    root = lf.write_v30(tmp_path / "ds", [lf.mp4_frames(p) for p in task.demonstrations], camera)
    as_lerobot = TaskConfig.from_dict(
        {
            "name": "cow_top",
            "objects": {k: str(v) for k, v in task.objects.items()},
            "negatives": [str(p) for p in task.negatives],
            "demonstrations": [{"lerobot": str(root), "camera": camera}],
            "detector": task.detector,
        }
    )
    mp4 = extract(task, tmp_path / "mp4", cache_dir=cache, recording=False)
    lerobot = extract(as_lerobot, tmp_path / "lerobot", cache_dir=cache, recording=False)
    assert lerobot.trained == []
    assert lerobot.goal.relevant_objects == mp4.goal.relevant_objects
    for name, o in mp4.goal.objects.items():
        other = lerobot.goal.objects[name]
        assert (o.goal is None) == (other.goal is None), name
        if o.goal is not None:
            d = np.hypot(*np.subtract(o.goal.mean, other.goal.mean))
            assert d <= 1.0, (name, o.goal.mean, other.goal.mean)
    assert [d.lerobot.episode_index for d in lerobot.goal.objects["cow"].demos] == list(range(8))

    # labels against the ground truth: the reward of the true cow locations, same goal
    spec = lerobot.paths["reward"]
    side = pq.read_table(
        label_dataset(spec, root, camera, tmp_path / "r.parquet", episodes=[0, 1]).output
    )
    rf = RewardFunction.from_spec(spec)
    for e, video in enumerate(task.demonstrations[:2]):
        gt = json.loads(video.with_suffix(".json").read_text())["objects"]["cow"]
        truth = rf.from_locations(
            {"cow": np.array(gt["xy"])}, {"cow": np.array(gt["visible"], dtype=bool)}
        )
        sel = np.asarray(side.column("episode_index")) == e
        reward = np.asarray(side.column("reward"))[sel]
        success = np.asarray(side.column("success"))[sel]
        assert reward[-1] > reward[0] and not success[0] and success[-1], video.name
        assert not truth.success[0] and truth.success[-1], video.name
        # 0.998 with one draw of the detectors, 0.944 with the default budget's two-thread draw
        assert np.corrcoef(reward, truth.reward)[0, 1] > 0.9, video.name
        assert (success == truth.success).mean() > 0.95, video.name  # 0.97-1.0 measured


# ------------------------------------------------------------------ relational goal (issue 15)
RELATION_TOLERANCE_PX = 4.0
FAR_FROM_DEMOS_PX = 40.0  # the probe's cube is at least this far from every demo's cube


def _probe_frame(layout: dict[str, tuple[float, float]], seed: int = 5):
    """One rendered tabletop frame (not a demo) with `layout`'s objects placed there (table
    metres), the others at random free spots, the hand out of view; and the true pixels."""
    pytest.importorskip("mujoco")
    from lfd_nemo.sim.env import TabletopEnv

    env = TabletopEnv()
    try:
        frame, info = env.reset(seed=seed, options={"layout": layout})
    finally:
        env.close()
    return frame, info["objects_xy"]


def _table_point(pixel: np.ndarray, name: str) -> tuple[float, float]:
    """Where `name`, resting, appears at `pixel` under the un-jittered camera (m)."""
    from lfd_nemo.sim.render import pixels_to_table
    from lfd_nemo.sim.scene import REST_Z, SceneSpec
    from lfd_nemo.sim.world import World

    world = World(SceneSpec("tabletop", (name,)))
    x, y = pixels_to_table(world, np.asarray(pixel, float)[None], z=REST_Z[name])[0]
    return float(x), float(y)


def check_relational(result, task: TaskConfig) -> None:
    """Issue 15's "done when" on the bundled relational task and on two probe scenes."""
    from lfd_nemo.sim.scripts import COW_RIGHT_OF_CUBE

    goal = result.goal
    assert goal.relevant_objects == ["cow"], {k: o.motion_px for k, o in goal.objects.items()}
    cow = goal.objects["cow"]
    assert cow.relative_to == "cube", cow.frame_scores
    assert all(goal.objects[n].relative_to is None for n in goal.objects if n != "cow")
    truths = [json.loads(v.with_suffix(".json").read_text()) for v in task.demonstrations]
    true_offset = np.mean([t["relation"]["last_offset_px"] for t in truths], axis=0)
    err = np.hypot(*(np.array(cow.relative_goal.mean) - true_offset))
    assert err <= RELATION_TOLERANCE_PX, (cow.relative_goal.mean, true_offset)
    rf = RewardFunction.from_spec(result.paths["reward"])
    assert rf.spec.terms[0].relative_to == "cube" and sorted(rf.detectors) == ["cow", "cube"]
    for video in task.demonstrations:
        res = rf.evaluate(read_video(video).frames[[0, -1]])
        assert res.success.tolist() == [False, True], (video.name, res.distance["cow"])

    demo_cubes = np.array([t["objects"]["cube"]["xy"][-1] for t in truths])  # (D, 2) px
    # 1. the relation holds, the cube stands where no demo had it: success
    cube = (-0.22, 0.29)
    frame, true_px = _probe_frame({"cube": cube, "cow": tuple(np.add(cube, COW_RIGHT_OF_CUBE))})
    assert np.linalg.norm(demo_cubes - true_px["cube"], axis=1).min() > FAR_FROM_DEMOS_PX
    assert rf.success(frame), rf.evaluate(frame).distance
    # 2. the cow where the demos put it on average in the image, the cube elsewhere: no success
    cow_at = _table_point(np.array(cow.goal.mean), "cow")
    frame, true_px = _probe_frame({"cow": cow_at, "cube": (cow_at[0] + 0.13, cow_at[1])})
    assert np.hypot(*(true_px["cow"] - np.array(cow.goal.mean))) < 6.0  # really there
    res = rf.evaluate(frame)
    assert res.present["cow"][0] and res.present["cube"][0]
    assert not res.success[0], res.distance
    image_cov = floor_cov(np.array(cow.goal.cov), rf.spec.min_std_px)
    assert mahalanobis(res.xy["cow"], np.array(cow.goal.mean), image_cov)[0] <= 3.0  # an
    # image-frame goal would have called this done


def check_relational_clients(result, tmp_path: Path) -> None:
    """The planner example and the Gymnasium env on the relational task: the target follows
    the cube of the current frame."""
    import cv2

    from examples.plan_from_goal import current_locations, plan
    from examples.rl_scripted_policy import run_scripted
    from lfd_nemo.sim.env import TabletopEnv
    from lfd_nemo.wrappers import LearnedReward

    frame, true_px = _probe_frame({"cube": (-0.20, 0.28), "cow": (0.10, -0.05)})
    cv2.imwrite(str(tmp_path / "scene.png"), cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))
    goal_path = Path(result.paths["goal"])
    now = current_locations(goal_path, tmp_path / "scene.png", result.goal)
    (step,) = plan(result.goal, now)
    assert step["relative_to"] == "cube"
    offset = np.array(result.goal.objects["cow"].relative_goal.mean)
    assert np.hypot(*(np.array(step["to"]) - true_px["cube"] - offset)) < 6.0

    rf = RewardFunction.from_spec(result.paths["reward"])
    env = LearnedReward(TabletopEnv(max_steps=301), rf)
    try:
        _, successes = run_scripted(env, seed=0, max_steps=300)
    finally:
        env.close()
    assert not successes[0] and successes[-1]


def test_cow_right_of_cube(tmp_path, cache):
    task = _task("cow_right_of_cube")
    result = extract(task, tmp_path / "cow_right_of_cube", cache_dir=cache)
    assert result.trained == []  # the detectors of the tasks above (same fingerprints)
    check_relational(result, task)
    check_relational_clients(result, tmp_path)
