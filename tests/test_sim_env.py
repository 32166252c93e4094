"""The Gymnasium env over the tabletop world and its scripted carry policy."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("mujoco")

import gymnasium as gym  # noqa: E402

from lfd_nemo.errors import InputError  # noqa: E402
from lfd_nemo.sim.env import CarryPolicy, TabletopEnv  # noqa: E402
from lfd_nemo.sim.motion import free_spot  # noqa: E402
from lfd_nemo.sim.render import table_to_pixels  # noqa: E402
from lfd_nemo.sim.scene import REST_Z  # noqa: E402


def _make(max_steps: int, seed: int = 0) -> TabletopEnv:
    e = TabletopEnv(max_steps=max_steps)
    try:
        e.reset(seed=seed)
    except InputError as err:  # pragma: no cover - machines without EGL/OSMesa
        pytest.skip(f"no GL backend: {err}")
    return e


@pytest.fixture
def env() -> TabletopEnv:
    e = _make(40)
    yield e
    e.close()


def test_reset_is_seeded_and_observations_are_frames(env: TabletopEnv) -> None:
    obs, info = env.reset(seed=3)
    assert obs.shape == (240, 320, 3) and obs.dtype == np.uint8
    assert env.observation_space.contains(obs)
    again, info2 = env.reset(seed=3)
    np.testing.assert_array_equal(obs, again)
    other, info3 = env.reset(seed=4)
    assert not np.array_equal(obs, other)
    assert set(info["objects_xy"]) == {"cable", "cow", "cube", "marker", "phone"}
    for name, xy in info3["objects_xy"].items():  # a random layout, all in view
        assert 0 <= xy[0] < 320 and 0 <= xy[1] < 240, name
    np.testing.assert_array_equal(env.render(), other)


def test_steps_move_the_hand_and_truncate(env: TabletopEnv) -> None:
    env.reset(seed=1)
    start = env.world.hand_pos.copy()
    obs, reward, terminated, truncated, info = env.step(np.array([-1, 0.5, -0.5, -1], np.float32))
    assert reward == 0.0 and not terminated and not truncated
    np.testing.assert_allclose(info["hand_pos"] - start, [-0.03, 0.015, -0.015], atol=1e-9)
    env.action_space.seed(0)
    for _ in range(39):
        assert not truncated
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert truncated


def test_carry_policy_puts_the_cow_on_the_target_pixel() -> None:
    env = _make(400)
    try:
        obs0, info = env.reset(seed=5)
        # a target pixel clear of the other objects, far from the cow
        rng = np.random.default_rng(0)
        cow = env.world.object_pos("cow")[:2]
        spots = [free_spot(env.world, "cow", rng) for _ in range(20)]
        spot = max(spots, key=lambda p: np.linalg.norm(p - cow))
        target = table_to_pixels(env.world, spot, z=REST_Z["cow"])[0]
        policy = CarryPolicy(env, "cow", target)
        start = info["objects_xy"]["cow"].copy()
        held_seen = False
        for _ in range(400):
            obs, _, _, truncated, info = env.step(policy())
            held_seen |= info["held"] == "cow"
            if policy.done or truncated:
                break
        assert policy.done and held_seen
        for _ in range(8):  # let it settle
            obs, _, _, _, info = env.step(np.array([0, 0, 0, -1], np.float32))
        assert np.linalg.norm(info["objects_xy"]["cow"] - target) < 3.0
        assert np.linalg.norm(start - target) > 30
        assert info["held"] is None
        assert not np.array_equal(obs, obs0)
    finally:
        env.close()


def test_registered_id_makes_the_env() -> None:
    _make(5).close()  # skips without a GL backend
    e = gym.make("lfd_nemo/Tabletop-v0", max_steps=5)
    try:
        obs, _ = e.reset(seed=0)
        assert obs.shape == (240, 320, 3)
        assert e.render().shape == (240, 320, 3)
    finally:
        e.close()


def test_reset_with_a_layout_places_those_objects(env: TabletopEnv) -> None:
    layout = {"cube": (-0.2, 0.28), "cow": (0.1, -0.05, 1.0)}
    _, info = env.reset(seed=1, options={"layout": layout})
    for name, pose in layout.items():
        want = table_to_pixels(env.world, np.array(pose[:2]), z=REST_Z[name])[0]
        assert np.hypot(*(info["objects_xy"][name] - want)) < 2.0, name  # settled in place
    phone = env.world.object_pos("phone")[:2].copy()
    env.reset(seed=2, options={"layout": layout})  # another seed: another camera jitter
    np.testing.assert_allclose(env.world.object_pos("cube")[:2], layout["cube"], atol=0.003)
    assert np.linalg.norm(env.world.object_pos("phone")[:2] - phone) > 0.01  # the rest random
    with pytest.raises(ValueError, match="not in the scene: ghost"):
        env.reset(seed=1, options={"layout": {"ghost": (0.0, 0.0)}})
