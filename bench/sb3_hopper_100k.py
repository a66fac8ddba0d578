"""The Hopper slow check's yardstick: Stable-Baselines3's SAC on Hopper-v5 at the settings of
examples/sac/hopper.toml, with the same evaluation schedule.

tests/test_slow_hopper.py trains stirl's SAC for 100k env steps at the SB3 / rl-zoo defaults
(docs/algorithms.md §2) beside this script on the same seed, and asks for stirl's mean best eval
return over seeds 0, 1 and 2 to be at least 0.9x SB3's. This runs SB3's own SAC
on the same budget and settings (hidden 256-256, lr 3e-4, batch 256, buffer 1e6, gamma 0.99,
tau 0.005, automatic entropy coefficient from 1.0 toward -|A|, 10 000 uniform random steps,
one gradient step per env step), and evaluates it the same way: every 10 000 env steps, 10
deterministic episodes on a separate env.

Prints one line per evaluation and a last line ``sb3 hopper seed=... best=... evals=[...]
seconds=...``. Run it with .bench-venv's python (bench/setup_venv.sh makes it).
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np
import stable_baselines3
import torch
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor

from sb3_common import hopper_sac

EVERY_STEPS = 10_000
EPISODES = 10


class Evaluate(BaseCallback):
    """Deterministic evaluation every ``EVERY_STEPS`` env steps, as stirl's eval tasks do."""

    def __init__(self, env: gym.Env, seed: int) -> None:
        super().__init__()
        self.env = env
        self.seed = seed
        self.returns: list[float] = []

    def _on_step(self) -> bool:
        if self.num_timesteps % EVERY_STEPS == 0:
            # Each evaluation starts from fresh seeded resets, so its 10 episodes differ.
            self.env.reset(seed=self.seed * 1_000_003 + self.num_timesteps)
            mean, _ = evaluate_policy(self.model, self.env, n_eval_episodes=EPISODES, deterministic=True)
            self.returns.append(float(mean))
            print(f"step {self.num_timesteps}: eval return {mean:.1f}", flush=True)
        return True


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=100_000, help="env steps (the slow check's budget)")
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    torch.set_num_threads(args.threads)
    model = hopper_sac(seed=args.seed, lr=3e-4, batch_size=256, learning_starts=10_000, ent_coef="auto_1.0")
    evaluate = Evaluate(Monitor(gym.make("Hopper-v5")), args.seed)
    started = time.perf_counter()
    model.learn(total_timesteps=args.steps, callback=evaluate)
    seconds = time.perf_counter() - started
    evals = ", ".join(f"{r:.0f}" for r in evaluate.returns)
    print(
        f"sb3 hopper seed={args.seed} best={np.max(evaluate.returns):.1f} evals=[{evals}] seconds={seconds:.0f} "
        f"threads={torch.get_num_threads()} sb3={stable_baselines3.__version__} torch={torch.__version__}",
        flush=True,
    )


if __name__ == "__main__":
    main()
