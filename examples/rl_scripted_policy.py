"""The learned reward on the demo world's Gymnasium env: a scripted carry vs a random policy.

    MUJOCO_GL=egl python examples/rl_scripted_policy.py out/cow_top/reward.json
    MUJOCO_GL=egl python examples/rl_scripted_policy.py out/cow_top/reward.json --plot reward.png

The env (`lfd_nemo.sim.env.TabletopEnv`, extra ``sim``) shows the tabletop of the demos; its
own reward is 0. `LearnedReward` puts the reward of reward.json on it: every step renders the
camera frame, runs the relevant objects' detectors and scores their locations against the
demonstrated goal. A scripted (privileged) policy carries each relevant object to its goal
mean; a random policy acts for as many steps. The learned reward should climb for the first
and `success` turn true; for the second it should stay low.

A relative term (``relative_to`` in reward.json, e.g. ``cow_right_of_cube``) has no fixed
pixel: the scripted policy carries the object to where the reward's own detector finds the
reference in the current frame plus the demonstrated offset, so each episode's random layout
gives another target.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from lfd_nemo.reward import RewardFunction
from lfd_nemo.wrappers import LearnedReward


def target_pixel(rf: RewardFunction, frame: np.ndarray, term) -> np.ndarray:
    """Where a term's object should go in this frame (px): its goal mean, or for a relative
    term the reference's detection plus the goal's mean offset."""
    if term.relative_to is None:
        return np.array(term.mean)
    res = rf.evaluate(frame)
    if not res.present[term.relative_to][0]:
        raise RuntimeError(f"the reference '{term.relative_to}' is not detected in the frame")
    return res.xy[term.relative_to][0] + np.array(term.mean)


def run_scripted(env: LearnedReward, seed: int, max_steps: int) -> tuple[list[float], list[bool]]:
    """Carry every relevant object to its goal, one after the other."""
    from lfd_nemo.sim.env import CarryPolicy

    frame, info = env.reset(seed=seed)
    rewards, successes = [info["learned_reward"]], [info["success"]]
    for term in env.reward_fn.spec.terms:
        target = target_pixel(env.reward_fn, frame, term)
        policy = CarryPolicy(env.unwrapped, term.object, target)
        while not policy.done and len(rewards) <= max_steps:
            frame, r, _, trunc, info = env.step(policy())
            rewards.append(float(r))
            successes.append(info["success"])
            if trunc:
                break
    return rewards, successes


def run_random(env: LearnedReward, seed: int, steps: int) -> tuple[list[float], list[bool]]:
    _, info = env.reset(seed=seed)
    env.action_space.seed(seed)
    rewards, successes = [info["learned_reward"]], [info["success"]]
    for _ in range(steps):
        _, r, _, trunc, info = env.step(env.action_space.sample())
        rewards.append(float(r))
        successes.append(info["success"])
        if trunc:
            break
    return rewards, successes


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("reward", type=Path, help="reward.json written by lfd-nemo extract")
    parser.add_argument("--seed", type=int, default=0, help="episode layout seed")
    parser.add_argument("--max-steps", type=int, default=400, help="steps per episode")
    parser.add_argument("--plot", type=Path, help="save the reward curves (needs matplotlib)")
    args = parser.parse_args(argv)

    from lfd_nemo.sim.env import TabletopEnv

    rf = RewardFunction.from_spec(args.reward)
    env = LearnedReward(TabletopEnv(max_steps=args.max_steps + 1), rf)
    try:
        scripted, s_ok = run_scripted(env, args.seed, args.max_steps)
        random_, r_ok = run_random(env, args.seed, len(scripted) - 1)
    finally:
        env.close()

    print(f"task '{rf.spec.task}', relevant objects: {', '.join(rf.objects) or 'none'}")
    print(
        f"{'policy':10} {'steps':>5} {'first':>7} {'last':>7} {'max':>7} {'success':>8} "
        f"{'success at step':>16}"
    )
    for name, r, ok in (("scripted", scripted, s_ok), ("random", random_, r_ok)):
        first_ok = next((i for i, s in enumerate(ok) if s), None)
        print(
            f"{name:10} {len(r) - 1:5d} {r[0]:7.3f} {r[-1]:7.3f} {max(r):7.3f} "
            f"{str(ok[-1]):>8} {'-' if first_ok is None else first_ok:>16}"
        )
    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(6, 3))
        ax.plot(scripted, label="scripted carry")
        ax.plot(random_, label="random actions")
        ax.set_xlabel("step (1/15 s)")
        ax.set_ylabel("learned reward")
        ax.set_ylim(-0.02, 1.02)
        ax.set_title(f"learned reward of '{rf.spec.task}' in TabletopEnv")
        ax.legend()
        fig.tight_layout()
        fig.savefig(args.plot, dpi=120)
        print(f"wrote {args.plot}")
    return 0 if s_ok[-1] else 1


if __name__ == "__main__":
    sys.exit(main())
