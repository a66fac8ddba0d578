"""Stable-Baselines3 SAC on a stirl learned reward, in a PointMaze variant.

The reward of an ST-IRL checkpoint (learned on stirl/PointMaze-v0) replaces the env's
own through stirl.wrappers.LearnedReward, SB3 trains on it, and the trained policy is
then scored on the true reward, which the wrapper keeps in info["original_env_rew"].
This is `stirl transfer` done by SB3 instead of stirl's learner.

    pip install './client-py[gym,sb3]' ./worker-py     # SB3 brings torch
    python examples/python/sb3_on_learned_reward.py stirl-data/runs/j-…/checkpoints/step-…
    python examples/python/sb3_on_learned_reward.py j-…  # the job's best, from $STIRL_SERVER

It prints one line per evaluation episode and then `success S/N, true return R`.
Settings follow examples/transfer/point_maze_iv.toml (64x64, lr 1e-3, γ 0.97, 1 000
random steps first), and so does the exploration: noise correlated over about 20 steps.
SAC's own noise is drawn afresh at every step, and with it alone the damped point
diffuses too little to find the goal disc from a wall (docs/algorithms.md §11). stirl's
`sac.noise_correlation = 0.95` keeps 95 % of the last step's noise; SB3's
Ornstein-Uhlenbeck action noise with θ = 0.05 does the same, added to SAC's sampled
action, and σ = 0.16 gives it a stationary spread of about 0.5."""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np
import stirl
import stirl_worker  # noqa: F401  (registers the stirl/PointMaze* envs)
from stable_baselines3 import SAC
from stable_baselines3.common.noise import OrnsteinUhlenbeckActionNoise
from stirl.wrappers import ORIGINAL_REWARD_KEY, LearnedReward


def evaluate(model: SAC, env: gym.Env, episodes: int, seed: int) -> tuple[int, float]:
    """Deterministic episodes on seeds training did not use: (successes, mean true return)."""
    successes, returns = 0, []
    for k in range(episodes):
        obs, _ = env.reset(seed=seed + 10_000 + k)
        true_return, done = 0.0, False
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, _, terminated, truncated, info = env.step(action)
            true_return += info[ORIGINAL_REWARD_KEY]
            done = terminated or truncated
        successes += bool(info.get("is_success", False))
        returns.append(true_return)
        print(f"episode {k}: true return {true_return:.1f}, success {bool(info.get('is_success'))}")
    return successes, float(np.mean(returns))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("reward", help="a reward checkpoint folder, or JOB or JOB/FOLDER")
    parser.add_argument("--env", default="stirl/PointMazeI-v0")
    parser.add_argument("--steps", type=int, default=20_000, help="SB3 env steps")
    parser.add_argument("--episodes", type=int, default=10, help="evaluation episodes")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    reward = stirl.load_reward(args.reward)
    print(f"reward {reward!r}")
    env = LearnedReward(gym.make(args.env), reward)
    noise = OrnsteinUhlenbeckActionNoise(np.zeros(2), np.full(2, 0.16), theta=0.05, dt=1.0)
    model = SAC(
        "MlpPolicy",
        env,
        learning_rate=1e-3,
        gamma=0.97,
        learning_starts=1_000,
        policy_kwargs={"net_arch": [64, 64]},
        action_noise=noise,
        seed=args.seed,
        device="cpu",
    )
    model.learn(total_timesteps=args.steps)
    successes, mean_return = evaluate(model, env, args.episodes, args.seed)
    print(
        f"SB3 SAC on {args.env}, {args.steps} steps on the learned reward: "
        f"success {successes}/{args.episodes}, true return {mean_return:.1f}"
    )


if __name__ == "__main__":
    main()
