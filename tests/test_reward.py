from __future__ import annotations

import math

import cv2
import gymnasium as gym
import numpy as np
import pytest

from lfd_nemo.errors import InputError
from lfd_nemo.reward import (
    RewardFunction,
    build_reward_spec,
    default_min_std,
    floor_cov,
    mahalanobis,
    term_value,
)
from lfd_nemo.spec import (
    DemoEntry,
    EndDetection,
    FrameSize,
    GoalSpec,
    GoalStats,
    ObjectGoal,
    RewardSpec,
    RewardTerm,
)
from lfd_nemo.wrappers import LearnedReward

H, W, S = 96, 128, 12  # frame height, width and square size of the tiny world, px
GOAL = (24.0, 20.0)

# ------------------------------------------------------------------------------- pure math


@pytest.mark.parametrize(
    ("cov", "min_std", "expected"),
    [
        ([[100.0, 0.0], [0.0, 1.0]], 2.0, [[100.0, 0.0], [0.0, 4.0]]),  # only the tight axis
        ([[0.0, 0.0], [0.0, 0.0]], 3.0, [[9.0, 0.0], [0.0, 9.0]]),  # degenerate -> circle
        ([[25.0, 0.0], [0.0, 16.0]], 2.0, [[25.0, 0.0], [0.0, 16.0]]),  # wide enough: unchanged
        # rank-1 along the diagonal: the long axis is kept, the short one floored
        ([[8.0, 8.0], [8.0, 8.0]], 1.0, [[8.5, 7.5], [7.5, 8.5]]),
    ],
)
def test_floor_cov(cov, min_std, expected):
    np.testing.assert_allclose(floor_cov(np.array(cov), min_std), expected, atol=1e-9)


@pytest.mark.parametrize(
    ("xy", "mean", "cov", "expected"),
    [
        ([[0, 0]], [0, 0], [[4, 0], [0, 9]], [0.0]),
        ([[2, 0]], [0, 0], [[4, 0], [0, 9]], [1.0]),
        ([[0, 9]], [0, 0], [[4, 0], [0, 9]], [3.0]),
        ([[3, 4], [6, 8]], [0, 0], [[1, 0], [0, 1]], [5.0, 10.0]),
    ],
)
def test_mahalanobis_hand_computed(xy, mean, cov, expected):
    np.testing.assert_allclose(mahalanobis(np.array(xy), np.array(mean), np.array(cov)), expected)


def test_term_value():
    r = term_value(np.array([0.0, 3.0, 6.0, 0.0]), np.array([True, True, True, False]))
    np.testing.assert_allclose(r, [1.0, math.exp(-0.5), math.exp(-2.0), 0.0])


def test_default_min_std():
    assert default_min_std(FrameSize(320, 240)) == pytest.approx(8.0)
    assert default_min_std(FrameSize(10, 10)) == 2.0


def goal_spec(relevant=("a",), mean_a=(10.0, 10.0)) -> GoalSpec:
    def obj(rel, mean, std):
        return ObjectGoal(
            relevant=rel,
            motion_px=50.0 if rel else 1.0,
            start=None,
            goal=GoalStats(
                mean, std, ((std[0] ** 2, 0.0), (0.0, std[1] ** 2)), (3 * std[0], 3 * std[1])
            ),
            demos=[
                DemoEntry("d.mp4", EndDetection((0.0, 0.0), 1.0, 0), EndDetection(mean, 1.0, 9))
            ],
        )

    return GoalSpec(
        task="t",
        frame_size=FrameSize(W, H),
        relevance_px=10.0,
        objects={
            "a": obj("a" in relevant, mean_a, (1.0, 5.0)),
            "b": obj("b" in relevant, (40.0, 30.0), (0.0, 0.0)),
        },
    )


def test_build_reward_spec_floors_and_keeps_only_relevant():
    spec = build_reward_spec(
        goal_spec(), {"a": "detectors/a.pt", "b": "detectors/b.pt"}, min_std_px=2.0
    )
    assert [t.object for t in spec.terms] == ["a"]
    assert spec.detectors == {"a": "detectors/a.pt"}
    np.testing.assert_allclose(spec.terms[0].cov, [[4.0, 0.0], [0.0, 25.0]], atol=1e-9)
    assert RewardSpec.from_json(spec.to_json()) == spec


def test_from_locations_two_terms_and_success():
    spec = build_reward_spec(
        goal_spec(relevant=("a", "b")), {"a": "a.pt", "b": "b.pt"}, min_std_px=2.0
    )
    rf = RewardFunction(spec, {"a": object(), "b": object()})  # detectors unused here
    xy = {
        "a": np.array([[10.0, 10.0], [10.0, 10.0], [16.0, 10.0]]),
        "b": np.array([[40.0, 30.0]] * 3),
    }
    present = {"a": np.array([True, True, True]), "b": np.array([True, False, True])}
    res = rf.from_locations(xy, present)
    np.testing.assert_allclose(res.terms["a"], [1.0, 1.0, math.exp(-0.5)])  # 6 px = 3 sigma (std 2)
    np.testing.assert_allclose(res.terms["b"], [1.0, 0.0, 1.0])
    np.testing.assert_allclose(res.reward, [1.0, 0.5, (1 + math.exp(-0.5)) / 2])
    assert res.success.tolist() == [True, False, True]  # b missing -> no success; 3 sigma inside
    res = rf.from_locations(
        {"a": np.array([[16.1, 10.0]]), "b": np.array([[40.0, 30.0]])},
        {"a": np.array([True]), "b": np.array([True])},
    )
    assert not res.success[0]


def test_no_relevant_object_reward_zero():
    spec = build_reward_spec(goal_spec(relevant=()), {"a": "a.pt", "b": "b.pt"})
    rf = RewardFunction(spec, {})
    img = np.zeros((H, W, 3), np.uint8)
    assert rf(img) == 0.0 and rf.success(img) is False and rf.terms(img) == {}


def test_missing_detector_is_an_error(tmp_path):
    spec = build_reward_spec(goal_spec(), {"a": "detectors/a.pt", "b": "b.pt"})
    with pytest.raises(InputError, match="no detector given for reward term 'a'"):
        RewardFunction(spec, {})
    spec.save(tmp_path / "reward.json")
    with pytest.raises(InputError, match="detector '.*a.pt' of object 'a' not found"):
        RewardFunction.from_spec(tmp_path / "reward.json")


# ------------------------------------------------------------ a real detector on a tiny world


def background() -> np.ndarray:
    """``(H, W, 3) uint8`` textured table (smooth colour blobs plus noise), fixed seed."""
    rng = np.random.default_rng(0)
    coarse = rng.uniform(40, 200, size=(H // 8, W // 8, 3)).astype(np.float32)
    bg = cv2.resize(coarse, (W, H), interpolation=cv2.INTER_CUBIC)
    bg += rng.normal(0, 12, size=bg.shape).astype(np.float32)
    return np.clip(bg, 0, 255).astype(np.uint8)


_CHECKER = (np.indices((S, S)).sum(axis=0) // 3) % 2
PATCH = np.where(_CHECKER[..., None] == 1, [230, 40, 40], [250, 220, 30]).astype(np.uint8)


def draw(bg: np.ndarray, xy, scale: int = 1) -> np.ndarray:
    """The square centred at `xy` (px) on `bg`, optionally upscaled by `scale`."""
    f = bg.copy()
    x0, y0 = round(xy[0] - (S - 1) / 2), round(xy[1] - (S - 1) / 2)
    xs, ys = slice(max(0, x0), min(W, x0 + S)), slice(max(0, y0), min(H, y0 + S))
    f[ys, xs] = PATCH[ys.start - y0 : ys.stop - y0, xs.start - x0 : xs.stop - x0]
    if scale != 1:
        f = cv2.resize(f, (W * scale, H * scale), interpolation=cv2.INTER_NEAREST)
    return f


def write_frames(folder, frames) -> None:
    folder.mkdir(parents=True)
    for i, f in enumerate(frames):
        cv2.imwrite(str(folder / f"{i:04d}.png"), cv2.cvtColor(f, cv2.COLOR_RGB2BGR))


@pytest.fixture(scope="module")
def reward_dir(tmp_path_factory):
    """A real detector of a red square (tiny budget) and a reward spec with goal GOAL."""
    from lfd_nemo.train import TrainConfig, train_detector

    root = tmp_path_factory.mktemp("square")
    bg = background()
    rng = np.random.default_rng(1)
    t = np.arange(240)
    cx = (W - 1) / 2 + (W / 2 - S) * np.sin(2 * np.pi * t / 97.0)
    cy = (H - 1) / 2 + (H / 2 - S) * np.sin(2 * np.pi * t / 61.0 + 1.0)

    def noisy(f):
        return np.clip(f + rng.normal(0, 3, f.shape), 0, 255).astype(np.uint8)

    write_frames(root / "pos", [noisy(draw(bg, p)) for p in zip(cx, cy, strict=True)])
    write_frames(root / "neg", [noisy(bg) for _ in range(120)])
    # One run of 60 steps: every test of this module passed with it at seeds 0-4 (2026-12-18;
    # 23 s at seeds 0-2, 41 s at seeds 3 and 4), against 57 s for the 2-restart, 150-step
    # budget it replaced.
    cfg = TrainConfig(height=48, steps=60, restarts=1)
    det = train_detector(root / "pos", [root / "neg"], cfg)
    det.save(root / "detectors" / "red.pt")
    spec = RewardSpec(
        task="square",
        frame_size=FrameSize(W, H),
        detectors={"red": "detectors/red.pt"},
        terms=[RewardTerm("red", GOAL, ((16.0, 0.0), (0.0, 16.0)))],
        min_std_px=4.0,
    )
    spec.save(root / "reward.json")
    return root


@pytest.mark.slow
def test_reward_function_on_real_detector(reward_dir):
    rf = RewardFunction.from_spec(reward_dir / "reward.json")
    bg = background()
    at_goal, near, far = draw(bg, GOAL), draw(bg, (GOAL[0] + 20, GOAL[1] + 8)), draw(bg, (100, 70))
    assert rf(at_goal) > 0.8
    assert rf(far) < 0.05
    assert rf(at_goal) > rf(near) > rf(far)
    assert rf.success(at_goal) and not rf.success(far)
    assert set(rf.terms(at_goal)) == {"red"}
    batch = np.stack([at_goal, near, far])
    r = rf.rewards(batch)
    assert r.shape == (3,) and r.dtype == np.float64
    assert np.all((r >= 0) & (r <= 1))
    np.testing.assert_allclose(r[0], rf(at_goal))
    assert rf.success_batch(batch).tolist() == [True, False, False]
    assert rf.terms_batch(batch)["red"].shape == (3,)
    # Images at twice the demo resolution map back to the demo frame's pixels.
    assert rf(draw(bg, GOAL, scale=2)) > 0.8
    with pytest.raises(InputError, match="RGB images"):
        rf.rewards(np.zeros((2, H, W), np.uint8))


class SquareEnv(gym.Env):
    """A red square on a textured table; the action moves it; render() gives RGB frames."""

    metadata = {"render_modes": ["rgb_array"]}

    def __init__(self, render_mode: str | None = "rgb_array", image_obs: bool = False) -> None:
        self.render_mode = render_mode
        self.image_obs = image_obs
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)  # px / 3 per step
        self.observation_space = (
            gym.spaces.Box(0, 255, (H, W, 3), np.uint8)
            if image_obs
            else gym.spaces.Box(0.0, float(W), (2,), np.float32)
        )
        self._bg = background()
        self.pos = np.array([100.0, 70.0])

    def _obs(self):
        return self.render() if self.image_obs else self.pos.astype(np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.pos = np.array([100.0, 70.0])
        return self._obs(), {}

    def step(self, action):
        self.pos = np.clip(self.pos + 4.0 * np.asarray(action, float), S, [W - S, H - S])
        return self._obs(), -1.0, False, False, {"pos": self.pos.copy()}

    def render(self):
        return draw(self._bg, self.pos)


@pytest.mark.slow
@pytest.mark.parametrize("image_obs", [False, True])
def test_wrapper_scripted_policy_reaches_goal(reward_dir, image_obs):
    rf = RewardFunction.from_spec(reward_dir / "reward.json")
    env = LearnedReward(SquareEnv(image_obs=image_obs), rf)
    obs, info = env.reset()
    assert info["success"] is False and set(info["reward_terms"]) == {"red"}
    rewards, successes = [info["learned_reward"]], [info["success"]]
    for _ in range(40):  # straight to the goal at 4 px per step, then stay
        d = np.array(GOAL) - env.unwrapped.pos
        obs, r, done, trunc, info = env.step(np.clip(d / 4.0, -1, 1))
        rewards.append(r)
        successes.append(info["success"])
        assert info["env_reward"] == -1.0 and info["learned_reward"] == r
        assert info["reward_terms"]["red"] == pytest.approx(r)  # one term: reward = term
    assert rewards[0] < 0.1 and rewards[-1] > 0.8
    assert successes[-1] and not successes[0]
    # The reward climbs on the way: compare the mean of the first and last quarters.
    assert np.mean(rewards[-10:]) > np.mean(rewards[10:20]) > np.mean(rewards[:10])

    env = LearnedReward(SquareEnv(image_obs=image_obs), rf, terminate_on_success=True)
    env.reset()
    steps, done = 0, False
    while not done and steps < 40:
        d = np.array(GOAL) - env.unwrapped.pos
        _, r, done, _, info = env.step(np.clip(d / 4.0, -1, 1))
        steps += 1
    assert done and info["success"] and r >= np.exp(-0.5) - 1e-9
    assert steps == successes.index(True)  # stops at the first successful step


@pytest.mark.slow
def test_wrapper_add_mode_and_bad_setup(reward_dir):
    rf = RewardFunction.from_spec(reward_dir / "reward.json")
    env = LearnedReward(SquareEnv(), rf, mode="add", scale=2.0)
    env.reset()
    _, r, _, _, info = env.step(np.zeros(2))
    assert r == pytest.approx(-1.0 + 2.0 * info["learned_reward"])
    with pytest.raises(InputError, match="render_mode='rgb_array'"):
        LearnedReward(SquareEnv(render_mode=None), rf, frame_source="render")
    with pytest.raises(InputError, match="mode must be one of"):
        LearnedReward(SquareEnv(), rf, mode="multiply")
    for scale in ("x", float("nan"), True):  # NaN rewards; a bare ValueError
        with pytest.raises(InputError, match="scale must be a finite number"):
            LearnedReward(SquareEnv(), rf, scale=scale)
    with pytest.raises(InputError, match="must be a RewardFunction, got PosixPath"):
        LearnedReward(SquareEnv(), reward_dir / "reward.json")  # it failed at reset()


# ------------------------------------------------------------------ the ONNX backend


@pytest.fixture(scope="module")
def reward_graph(reward_dir, tmp_path_factory):
    """reward_dir's reward exported with `lfd-nemo export` (tests/test_export.py: detectors)."""
    pytest.importorskip("onnxruntime", reason="the 'onnx' extra (pip install 'lfd-nemo[onnx]')")
    from lfd_nemo.cli import main

    graph = tmp_path_factory.mktemp("onnx") / "reward.onnx"
    assert main(["-q", "export", str(reward_dir / "reward.json"), "-o", str(graph)]) == 0
    return graph


def path_frames(scale: int) -> np.ndarray:
    """The square on a path from far away through the goal, ``(12, H * s, W * s, 3)``."""
    bg = background()
    xs = np.linspace(110, 10, 12)
    ys = np.linspace(80, 12, 12)
    return np.stack([draw(bg, (x, y), scale) for x, y in zip(xs, ys, strict=True)])


@pytest.mark.slow
@pytest.mark.parametrize("scale", [1, 2])
def test_onnx_reward_equals_torch(reward_dir, reward_graph, scale):
    torch_rf = RewardFunction.from_spec(reward_dir / "reward.json")
    for det in torch_rf.detectors.values():
        det.precision = "fp32"  # the graph is fp32; a bf16 CPU would autocast the torch side
    onnx_rf = RewardFunction.from_spec(
        reward_dir / "reward.json", backend="onnx", graph=reward_graph, threads=1
    )
    assert onnx_rf.backend == "onnx" and onnx_rf.graph.kind == "reward"
    imgs = path_frames(scale)
    want, got = torch_rf.evaluate(imgs), onnx_rf.evaluate(imgs)
    assert want.success.any() and not want.success.all()  # the path reaches the goal
    np.testing.assert_allclose(got.reward, want.reward, atol=1e-4)
    np.testing.assert_allclose(got.terms["red"], want.terms["red"], atol=1e-4)
    np.testing.assert_array_equal(got.success, want.success)
    np.testing.assert_array_equal(got.present["red"], want.present["red"])
    assert np.abs(got.xy["red"] - want.xy["red"]).max() < 0.5
    # the one-image calls and a batch caller's calls work the same on both backends
    assert onnx_rf(imgs[-1]) == pytest.approx(torch_rf(imgs[-1]), abs=1e-4)
    np.testing.assert_allclose(onnx_rf.rewards(imgs), want.reward, atol=1e-4)
    assert onnx_rf.terms(imgs[0]).keys() == {"red"}


@pytest.mark.slow
def test_onnx_reward_cli_matches_torch(reward_dir, reward_graph, tmp_path):
    from lfd_nemo.cli import main

    write_frames(tmp_path / "clip", path_frames(1))
    spec, clip = str(reward_dir / "reward.json"), str(tmp_path / "clip")
    assert main(["-q", "reward", spec, clip, "-o", str(tmp_path / "t.csv")]) == 0
    args = ["--backend", "onnx", "--graph", str(reward_graph)]
    assert main(["-q", "reward", spec, clip, *args, "-o", str(tmp_path / "o.csv")]) == 0
    t = np.genfromtxt(tmp_path / "t.csv", delimiter=",", names=True)
    o = np.genfromtxt(tmp_path / "o.csv", delimiter=",", names=True)
    assert t.dtype.names == o.dtype.names and len(t) == 12
    # the graph is fp32; on a bf16 CPU the CLI's torch side autocasts (up to 6e-4 off,
    # 2026-12-24); test_onnx_reward_equals_torch compares both in fp32 at 1e-4
    bf16 = any(d.precision == "bf16" for d in RewardFunction.from_spec(spec).detectors.values())
    np.testing.assert_allclose(o["reward"], t["reward"], atol=2e-3 if bf16 else 1e-4)
    np.testing.assert_array_equal(o["success"], t["success"])


@pytest.mark.slow
def test_onnx_reward_refuses_a_missing_or_stale_graph(reward_dir, reward_graph, tmp_path):
    import shutil

    import torch

    from lfd_nemo.detector import Detector

    shutil.copytree(reward_dir / "detectors", tmp_path / "detectors")
    shutil.copy(reward_dir / "reward.json", tmp_path / "reward.json")
    with pytest.raises(InputError, match=r"reward.onnx' not found: write it with 'lfd-nemo export"):
        RewardFunction.from_spec(tmp_path / "reward.json", backend="onnx")
    with pytest.raises(InputError, match="backend must be 'torch' or 'onnx'"):
        RewardFunction.from_spec(tmp_path / "reward.json", backend="tensorrt")
    det = Detector.load(tmp_path / "detectors" / "red.pt")  # retrained, say
    with torch.no_grad():
        det.model.head.bias += 1.0
    det.save(tmp_path / "detectors" / "red.pt")
    with pytest.raises(InputError, match="exported from another detector of object 'red'"):
        RewardFunction.from_spec(tmp_path / "reward.json", backend="onnx", graph=reward_graph)


@pytest.mark.slow
def test_onnx_reward_runs_without_torch(reward_dir, reward_graph, tmp_path):
    """The onnx backend imports no torch module: a robot with numpy, cv2 and onnxruntime
    runs it (torch blocked in a fresh interpreter)."""
    import subprocess
    import sys

    np.save(tmp_path / "frames.npy", path_frames(1))
    script = tmp_path / "robot.py"
    script.write_text(
        "import sys\n"
        "sys.modules['torch'] = None  # import torch now fails\n"
        "import numpy as np\n"
        "from lfd_nemo.reward import RewardFunction\n"
        "spec, graph, frames, out = sys.argv[1:]\n"
        "rf = RewardFunction.from_spec(spec, backend='onnx', graph=graph, threads=1)\n"
        "np.save(out, rf.rewards(np.load(frames)))\n"
        "assert not [m for m in sys.modules if m.split('.')[0] == 'torch' and sys.modules[m]]\n"
    )
    args = [reward_dir / "reward.json", reward_graph, tmp_path / "frames.npy", tmp_path / "r.npy"]
    cmd = [sys.executable, str(script), *map(str, args)]
    subprocess.run(cmd, check=True, timeout=120)
    torch_rf = RewardFunction.from_spec(reward_dir / "reward.json")
    for det in torch_rf.detectors.values():
        det.precision = "fp32"
    want = torch_rf.rewards(path_frames(1))
    np.testing.assert_allclose(np.load(tmp_path / "r.npy"), want, atol=1e-4)


# ------------------------------------------------------------- relative goals (issue 15)


def _relational_goal() -> GoalSpec:
    from test_frames import FLOOR, _world

    from lfd_nemo.frames import choose_frames

    objects = choose_frames(_world(8, 0, relation=True), FLOOR)
    return GoalSpec(task="rel", frame_size=FrameSize(320, 240), relevance_px=10.0, objects=objects)


def _relational_reward() -> RewardFunction:
    dets = {n: f"detectors/{n}.pt" for n in ("cow", "cube", "marker")}
    spec = build_reward_spec(_relational_goal(), dets, min_std_px=8.0)
    return RewardFunction(spec, {"cow": object(), "cube": object()})


def test_relative_term_in_the_spec():
    goal = _relational_goal()
    spec = build_reward_spec(goal, {n: f"detectors/{n}.pt" for n in goal.objects}, 8.0)
    (term,) = spec.terms
    assert term.object == "cow" and term.relative_to == "cube"
    assert term.mean == goal.objects["cow"].relative_goal.mean  # the offset, not a pixel
    assert spec.detectors == {"cow": "detectors/cow.pt", "cube": "detectors/cube.pt"}
    assert RewardSpec.from_json(spec.to_json()) == spec
    assert GoalSpec.from_json(goal.to_json()) == goal
    assert '"relative_to": "cube"' in spec.to_json()


def test_relative_reward_scores_the_offset_wherever_the_reference_is():
    rf = _relational_reward()
    mean = np.array(rf.spec.terms[0].mean)
    cube = np.array([[20.0, 200.0], [300.0, 30.0], [20.0, 200.0], [150.0, 120.0]])
    cow = cube + mean
    cow[3] = rf_image_mean = np.array(_relational_goal().objects["cow"].goal.mean)
    present = {"cow": np.ones(4, bool), "cube": np.array([True, True, False, True])}
    res = rf.from_locations({"cow": cow, "cube": cube}, present)
    # far corners, never a demo's cube: the relation holds -> success
    assert res.success.tolist() == [True, True, False, False]
    np.testing.assert_allclose(res.terms["cow"][:2], 1.0)
    assert res.terms["cow"][2] == 0.0  # the reference not detected: term 0, no success
    # the cow at the demos' mean image location, the cube elsewhere: far from the goal
    assert res.distance["cow"][3] > 3.0, rf_image_mean
    assert sorted(res.xy) == ["cow", "cube"]


class _FixedDetector:
    """Says every image shows the object at one pixel (for the reward's plumbing only)."""

    def __init__(self, xy, present=True):
        self.xy, self.present = xy, present

    def detect(self, images):
        from lfd_nemo.detector import Detections

        n = len(images)
        return Detections(
            xy=np.tile(np.asarray(self.xy, np.float32), (n, 1)),
            confidence=np.ones(n, np.float32),
            present=np.full(n, self.present),
        )


def test_images_of_another_aspect_ratio_are_scored_with_one_warning(caplog):
    """4:3 demonstrations; a 16:9 image is another camera (or a crop): said once."""
    spec = _relational_reward().spec  # 320x240
    rf = RewardFunction(spec, {"cow": _FixedDetector((1.0, 2.0)), "cube": _FixedDetector((3, 4))})
    with caplog.at_level("WARNING", logger="lfd_nemo.reward"):
        rf.rewards(np.zeros((2, 480, 640, 3), np.uint8))  # the same camera, larger: silent
        rf.rewards(np.zeros((1, 239, 321, 3), np.uint8))  # a rounded resize: silent
        assert not caplog.records
        for shape in [(1, 432, 768, 3)] * 3 + [(1, 100, 300, 3)]:
            assert rf.rewards(np.zeros(shape, np.uint8)).shape == (1,)
    said = [r.getMessage() for r in caplog.records]
    assert len(said) == 1 and "768x432 images" in said[0] and "320x240" in said[0], said


def test_one_image_of_another_shape_says_how_to_make_it_rgb():
    rf = RewardFunction(
        _relational_reward().spec, {"cow": _FixedDetector((1, 2)), "cube": _FixedDetector((3, 4))}
    )
    with pytest.raises(InputError, match=r"for a batch .* use rf.rewards\(frames\)"):
        rf(np.zeros((2, 240, 320, 3), np.uint8))
    for shape, hint in [
        ((240, 320), "COLOR_GRAY2RGB"),
        ((240, 320, 1), "COLOR_GRAY2RGB"),
        ((240, 320, 4), r"RGBA: image\[..., :3\]"),
        ((3, 240, 320), r"channels first\? use image.transpose\(1, 2, 0\)"),
    ]:
        with pytest.raises(InputError, match=hint) as err:
            rf.success(np.zeros(shape, np.uint8))
        assert f"got shape {shape}:" in str(err.value) and "batch" not in str(err.value)


def test_relative_reward_detects_the_reference_in_the_same_image():
    spec = _relational_reward().spec
    mean = np.array(spec.terms[0].mean)
    images = np.zeros((2, 240, 320, 3), np.uint8)
    cube = np.array([60.0, 180.0])
    rf = RewardFunction(spec, {"cow": _FixedDetector(cube + mean), "cube": _FixedDetector(cube)})
    assert rf.success_batch(images).tolist() == [True, True]
    rf = RewardFunction(
        spec, {"cow": _FixedDetector(cube + mean), "cube": _FixedDetector(cube, present=False)}
    )
    assert rf.rewards(images).tolist() == [0.0, 0.0]
    with pytest.raises(InputError, match="no detector given for reward term 'cube'"):
        RewardFunction(spec, {"cow": _FixedDetector(cube)})


@pytest.mark.parametrize(
    ("ref", "message"),
    [("cow", "that is the term's own object"), ("phone", "'detectors' has no entry for it")],
)
def test_relative_term_validation(ref, message):
    d = _relational_reward().spec.to_dict()
    d["terms"][0]["relative_to"] = ref
    with pytest.raises(InputError, match=message):
        RewardSpec.from_dict(d)


@pytest.mark.filterwarnings("error")  # numpy's overflow warning was a raw line on stderr
def test_a_distance_too_large_for_a_float_is_inf_and_rewards_nothing():
    from lfd_nemo.reward import mahalanobis, term_value

    d = mahalanobis(np.zeros((1, 2)), np.array([1e308, 1e308]), np.eye(2))
    assert np.isinf(d[0]) and term_value(d, np.array([True]))[0] == 0.0
