"""A Gymnasium env over the tabletop demo world: move the hand, grasp, release; see RGB frames.

The observation (and `render()`) is the camera's RGB frame, `(240, 320, 3) uint8`, from the
same scene and camera as the bundled demos (with the same kind of per-episode camera jitter).
The env's own reward is 0: it is meant to be wrapped with a learned reward
(`lfd_nemo.reward`), which sees only the frames. `info` carries privileged ground truth
(object pixels, held object) for evaluation and for the scripted policy below.

Action `(4,) float32 in [-1, 1]`: hand displacement `(dx, dy, dz) * MAX_STEP_M` in table
coordinates (x to the image's right, y away from the camera, z up) and a grasp command
(`> 0` closes the hand: it grasps the object within reach; `<= 0` opens it).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from lfd_nemo.sim import motion, scripts
from lfd_nemo.sim.dataset import CAMERA_JITTER_LOOKAT, CAMERA_JITTER_POS
from lfd_nemo.sim.render import SceneRenderer, pixels_to_table, project
from lfd_nemo.sim.scene import FPS, HEIGHT, REST_Z, TABLETOP_OBJECTS, WIDTH, SceneSpec
from lfd_nemo.sim.world import World

MAX_STEP_M = 0.03  # m, the largest hand displacement per step (0.45 m/s at 15 fps)
GRASP_REACH_M = 0.035  # m, how close the hand must be to an object's grip point to grasp it
HAND_LOW = np.array([-0.35, -0.25, 0.0])  # m, hand position limits
HAND_HIGH = np.array([0.50, 0.40, 0.35])  # m


class TabletopEnv(gym.Env):
    """The tabletop of the demos as an RL environment (see the module docstring).

    Args:
        render_mode: only "rgb_array".
        max_steps: episode length (truncation), in steps of 1 / 15 s.
        objects: objects on the table (default: all five).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": FPS}

    def __init__(
        self,
        render_mode: str | None = "rgb_array",
        max_steps: int = 300,
        objects: tuple[str, ...] = TABLETOP_OBJECTS,
    ) -> None:
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be 'rgb_array' or None, got {render_mode!r}")
        self.render_mode = render_mode
        self.max_steps = max_steps
        self.objects = tuple(objects)
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(4,), dtype=np.float32)
        self.observation_space = gym.spaces.Box(0, 255, shape=(HEIGHT, WIDTH, 3), dtype=np.uint8)
        self.world: World | None = None
        self._renderer: SceneRenderer | None = None
        self._frame = np.zeros((HEIGHT, WIDTH, 3), np.uint8)
        self._steps = 0

    # ------------------------------------------------------------------------ gym API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """A new random layout (as in the demos), hand out of view.

        ``options={"layout": {"cube": (x, y), "cow": (x, y, heading)}}`` puts those objects
        there (table metres, radians) and the others at random free spots.
        """
        super().reset(seed=seed)
        rng = self.np_random
        offset = np.concatenate(
            [
                rng.uniform(-CAMERA_JITTER_POS, CAMERA_JITTER_POS, 3),
                rng.uniform(-CAMERA_JITTER_LOOKAT, CAMERA_JITTER_LOOKAT, 3),
            ]
        )
        if self._renderer is not None:
            self._renderer.close()
        self.world = World(SceneSpec("tabletop", self.objects), camera_offset=offset)
        layout = (options or {}).get("layout")
        if layout:
            scripts.given_layout(self.world, rng, dict(layout))
        else:
            scripts.random_layout(self.world, rng)
        self._renderer = SceneRenderer(self.world)
        self._steps = 0
        self._frame = self._renderer.rgb()
        return self._frame.copy(), self._info()

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Move the hand, grasp or release, advance 1 / 15 s."""
        if self.world is None or self._renderer is None:
            raise RuntimeError("call reset() before step()")
        w = self.world
        a = np.clip(np.asarray(action, dtype=np.float64).reshape(4), -1.0, 1.0)
        target = np.clip(w.hand_pos + a[:3] * MAX_STEP_M, HAND_LOW, HAND_HIGH)
        if a[3] > 0 and w.held is None:
            name = self._reachable_object()
            if name is not None:
                w.grasp(name)
        elif a[3] <= 0 and w.held is not None:
            w.release()
        w.step_frame(target)
        self._steps += 1
        self._frame = self._renderer.rgb()
        truncated = self._steps >= self.max_steps
        return self._frame.copy(), 0.0, False, truncated, self._info()

    def render(self) -> np.ndarray:
        """The current camera frame, (240, 320, 3) uint8 RGB."""
        return self._frame.copy()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # ---------------------------------------------------------------------- helpers
    def _reachable_object(self) -> str | None:
        assert self.world is not None
        best, best_d = None, GRASP_REACH_M
        for name in self.objects:
            d = float(np.linalg.norm(motion.grip_point(self.world, name) - self.world.hand_pos))
            if d <= best_d:
                best, best_d = name, d
        return best

    def _info(self) -> dict[str, Any]:
        assert self.world is not None
        w = self.world
        xy = project(w, np.stack([w.object_pos(n) for n in self.objects]))
        return {
            "objects_xy": {n: xy[k].copy() for k, n in enumerate(self.objects)},  # px, GT
            "held": w.held,
            "hand_pos": w.hand_pos.copy(),  # m
        }

    def table_point(self, name: str, xy_px: np.ndarray) -> np.ndarray:
        """(2,) table position (m) where `name`, resting, projects to pixel `xy_px`."""
        assert self.world is not None
        return pixels_to_table(self.world, np.asarray(xy_px, float)[None], z=REST_Z[name])[0]


class CarryPolicy:
    """Scripted (privileged) policy: carry object `name` to pixel `target_px`, then withdraw.

    It reads object positions from `env.world`, so it is for demos and tests of a learned
    reward, not a learned policy. Call it with nothing; it returns the next action, and
    `done` turns true once the hand has withdrawn.

    Args:
        env: a `TabletopEnv` after `reset()`.
        name: the object to carry.
        target_px: (2,) where its centre should end up, original pixels (x = column, y = row).
    """

    def __init__(self, env: TabletopEnv, name: str, target_px: np.ndarray) -> None:
        self.env = env
        self.name = name
        self.target = env.table_point(name, target_px)
        self.phase = 0
        self.done = False

    def _toward(self, goal: np.ndarray, grasp: bool, tol: float = 0.004) -> tuple[np.ndarray, bool]:
        w = self.env.world
        assert w is not None
        delta = goal - w.hand_pos
        step = np.clip(delta / MAX_STEP_M, -1.0, 1.0)
        action = np.concatenate([step, [1.0 if grasp else -1.0]]).astype(np.float32)
        return action, bool(np.linalg.norm(delta) < tol)

    def __call__(self) -> np.ndarray:
        w = self.env.world
        assert w is not None
        z_carry = REST_Z[self.name] + motion.LIFT
        phases = [  # (hand goal, grasp closed)
            lambda: (motion.grip_point(w, self.name) + [0, 0, 0.06], False),
            lambda: (motion.grip_point(w, self.name), False),
            lambda: (motion.grip_point(w, self.name), True),  # close the hand
            lambda: (w.hand_target_for(np.r_[self.target, z_carry]), True),
            lambda: (w.hand_target_for(np.r_[self.target, REST_Z[self.name] + 0.002]), True),
            lambda: (w.hand_pos + [0, 0, 0.0], False),  # open the hand
            lambda: (motion.OUT_OF_VIEW, False),
        ]
        if self.phase >= len(phases):
            self.done = True
            return np.array([0, 0, 0, -1], np.float32)
        goal, grasp = phases[self.phase]()
        action, reached = self._toward(np.asarray(goal, float), grasp)
        if self.phase == 2:
            reached = w.held == self.name
        elif self.phase == 5:
            reached = w.held is None
        if reached:
            self.phase += 1
        return action


gym.register(id="lfd_nemo/Tabletop-v0", entry_point="lfd_nemo.sim.env:TabletopEnv")
