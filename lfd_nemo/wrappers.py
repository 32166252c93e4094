"""A Gymnasium wrapper that puts the learned reward on any env that renders RGB frames.

    env = gymnasium.make("...", render_mode="rgb_array")
    env = LearnedReward(env, RewardFunction.from_spec("out/cow_top/reward.json"))
    obs, reward, terminated, truncated, info = env.step(action)
    info["reward_terms"], info["success"], info["env_reward"]

The frame the reward looks at is the observation when that is an ``(H, W, 3) uint8`` image,
else ``env.render()`` (which needs ``render_mode="rgb_array"``); `frame_source` forces one.
"""

from __future__ import annotations

from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np

from lfd_nemo.errors import InputError
from lfd_nemo.reward import RewardFunction

FRAME_SOURCES = ("auto", "observation", "render")
MODES = ("replace", "add")


def _is_rgb(x: Any) -> bool:
    return isinstance(x, np.ndarray) and x.ndim == 3 and x.shape[2] == 3 and x.dtype == np.uint8


class LearnedReward(gym.Wrapper):
    """Replace (or augment) an env's reward with the reward learned from demonstrations.

    Args:
        env: Any Gymnasium env whose observation is an RGB image or that renders
            ``rgb_array`` frames.
        reward_fn: The learned reward (`RewardFunction.from_spec`).
        mode: ``"replace"``: the step reward is the learned reward; ``"add"``: env reward +
            ``scale`` * learned reward.
        scale: Factor on the learned reward.
        frame_source: ``"auto"``, ``"observation"`` or ``"render"``.
        terminate_on_success: End the episode (``terminated=True``) when `success` is true.

    ``info`` gains ``learned_reward`` (float), ``reward_terms`` (object -> float),
    ``success`` (bool) and ``env_reward`` (the wrapped env's reward), on reset too (without
    ``env_reward``).
    """

    def __init__(
        self,
        env: gym.Env,
        reward_fn: RewardFunction,
        *,
        mode: str = "replace",
        scale: float = 1.0,
        frame_source: str = "auto",
        terminate_on_success: bool = False,
    ) -> None:
        super().__init__(env)
        if not callable(getattr(reward_fn, "evaluate", None)):  # e.g. the spec's path
            raise InputError(
                f"reward_fn must be a RewardFunction, got {type(reward_fn).__name__}: load it "
                f"with RewardFunction.from_spec('out/<task>/reward.json')"
            )
        if isinstance(scale, bool) or not isinstance(scale, int | float) or not np.isfinite(scale):
            raise InputError(f"scale must be a finite number, got {scale!r}")
        if mode not in MODES:
            raise InputError(f"mode must be one of {', '.join(MODES)}, got {mode!r}")
        if frame_source not in FRAME_SOURCES:
            raise InputError(
                f"frame_source must be one of {', '.join(FRAME_SOURCES)}, got {frame_source!r}"
            )
        if frame_source == "render" and getattr(env, "render_mode", None) != "rgb_array":
            raise InputError(
                "the learned reward needs RGB frames: create the env with render_mode='rgb_array'"
            )
        self.reward_fn = reward_fn
        self.mode = mode
        self.scale = float(scale)
        self.frame_source = frame_source
        self.terminate_on_success = terminate_on_success

    def _frame(self, obs: Any) -> np.ndarray:
        if self.frame_source == "observation" or (self.frame_source == "auto" and _is_rgb(obs)):
            if not _is_rgb(obs):
                raise InputError("the observation is not an (H, W, 3) uint8 RGB image")
            return obs
        frame = self.env.render()
        if not _is_rgb(frame):
            raise InputError(
                "env.render() did not return an (H, W, 3) uint8 frame: create the env with "
                "render_mode='rgb_array'"
            )
        return frame

    def _learned(self, obs: Any) -> dict[str, Any]:
        res = self.reward_fn.evaluate(self._frame(obs))
        return {
            "learned_reward": float(res.reward[0]),
            "reward_terms": {k: float(v[0]) for k, v in res.terms.items()},
            "success": bool(res.success[0]),
        }

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        info = dict(info)
        info.update(self._learned(obs))
        return obs, info

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        info = dict(info)
        learned = self._learned(obs)
        info.update(learned, env_reward=float(reward))
        r = self.scale * learned["learned_reward"]
        if self.mode == "add":
            r += float(reward)
        if self.terminate_on_success and learned["success"]:
            terminated = True
        return obs, r, terminated, truncated, info
