"""The Stable-Baselines3 SAC that the benchmarks measure stirl against, built in one place.

Every comparison uses Hopper-v5, 256-256 networks, a 1e6 buffer, gamma 0.99, tau 0.005 with a
target update every step, and one gradient step per env step, on the CPU unless `device` names
a GPU; the scripts differ only in the arguments here. Run with .bench-venv's python (bench/setup_venv.sh makes it).
"""

from __future__ import annotations

import gymnasium as gym
from stable_baselines3 import SAC


def hopper_sac(*, seed: int, lr: float, batch_size: int, learning_starts: int, ent_coef: float | str, target_entropy: float | str = "auto", device: str = "cpu") -> SAC:
    """`ent_coef` is a fixed coefficient or SB3's "auto_<initial>"; `target_entropy` "auto" is -|A|."""
    return SAC(
        "MlpPolicy",
        gym.make("Hopper-v5"),
        learning_rate=lr,
        buffer_size=1_000_000,
        learning_starts=learning_starts,
        batch_size=batch_size,
        tau=0.005,
        gamma=0.99,
        train_freq=1,
        gradient_steps=1,
        ent_coef=ent_coef,
        target_update_interval=1,
        target_entropy=target_entropy,
        policy_kwargs={"net_arch": [256, 256]},
        device=device,
        seed=seed,
        verbose=0,
    )
