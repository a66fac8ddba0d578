"""Benchmark (a), SB3 side: SAC gradient steps per second on Hopper-v5.

Builds Stable-Baselines3's ``SAC("MlpPolicy", "Hopper-v5")`` with the settings of
``bench/src/bin/sac_updates.rs`` (hidden 256-256, batch 256 by default (`--batch`), lr 3e-4, gamma 0.99,
tau 0.005, automatic entropy coefficient from 1.0 toward -3; SB3's defaults, set
explicitly), on the CPU or on the GPU that ``--device`` names. Its replay buffer gets 10 000 uniform random
transitions from the real environment; after untimed warm-up steps,
``model.train(gradient_steps=N, batch_size=B)`` is timed. Like stirl's update
loop, each gradient step samples its own minibatch from the buffer.

Prints one line: ``sb3 updates_per_s=... updates=... seconds=... threads=...``.
Run it with .bench-venv's python (bench/setup_venv.sh makes it).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch
from stable_baselines3 import SAC
from stable_baselines3.common.logger import Logger

from sb3_common import hopper_sac

TRANSITIONS = 10_000


def fill_replay(model: SAC, transitions: int) -> None:
    """Steps the model's (vectorised) env with uniform random actions, storing
    each transition as SB3's own collection loop does."""
    env = model.get_env()
    assert env is not None
    obs = env.reset()
    for _ in range(transitions):
        actions = np.array([env.action_space.sample() for _ in range(env.num_envs)])
        new_obs, rewards, dones, infos = env.step(actions)
        next_obs = new_obs.copy()
        for i, done in enumerate(dones):
            if done and infos[i].get("terminal_observation") is not None:
                next_obs[i] = infos[i]["terminal_observation"]
        # Hopper's action box is [-1, 1], so the buffer's scaled actions are the actions.
        model.replay_buffer.add(obs, next_obs, actions, rewards, dones, infos)
        obs = new_obs


def synchronize(device: str) -> None:
    """Waits for the GPU's queued kernels, so the clock covers them."""
    if device.startswith("cuda"):
        torch.cuda.synchronize(device)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--updates", type=int, default=2000, help="timed gradient steps")
    parser.add_argument("--warmup", type=int, default=50, help="untimed gradient steps first")
    parser.add_argument("--threads", type=int, default=None, help="torch intra-op threads (default: torch's)")
    parser.add_argument("--batch", type=int, default=256, help="minibatch size of each gradient step")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--device", default="cpu", help='torch device of the networks, "cpu" or "cuda[:N]"')
    args = parser.parse_args()

    if args.threads is not None:
        torch.set_num_threads(args.threads)

    model = hopper_sac(seed=args.seed, lr=3e-4, batch_size=args.batch, learning_starts=0, ent_coef="auto_1.0", target_entropy=-3.0, device=args.device)
    # train() records its losses; a logger with no outputs keeps them in memory only.
    model.set_logger(Logger(folder=None, output_formats=[]))
    fill_replay(model, TRANSITIONS)
    assert model.replay_buffer.size() == TRANSITIONS

    model.train(gradient_steps=args.warmup, batch_size=args.batch)
    synchronize(args.device)
    start = time.perf_counter()
    model.train(gradient_steps=args.updates, batch_size=args.batch)
    synchronize(args.device)
    seconds = time.perf_counter() - start

    print(
        f"sb3 updates_per_s={args.updates / seconds:.1f} updates={args.updates} seconds={seconds:.3f} threads={torch.get_num_threads()} batch={args.batch} device={args.device}",
        flush=True,
    )


if __name__ == "__main__":
    main()
