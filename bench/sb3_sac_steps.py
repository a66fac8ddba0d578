"""Benchmark (d), SB3 side: seconds per 1 000 env steps of Stable-Baselines3's SAC on Hopper-v5.

The yardstick for an ST-IRL iteration (``bench/irl_iteration.sh``): SB3's own
``SAC.learn`` loop at the SAC settings stirl's IRL jobs use (f-IRL's): hidden 256-256,
batch 100, lr 1e-3, fixed entropy coefficient 0.2, gamma 0.99, tau 0.005, one gradient
step per env step (``train_freq=1``, ``gradient_steps=1``), 1 000 random steps first
(``learning_starts``), on the CPU or on the GPU that ``--device`` names. The clock starts
when the 1 000th env step has been taken and stops when ``learn`` returns, so it covers
``--steps`` env steps and as many gradient steps (each on a minibatch sampled from the
buffer), plus SB3's bookkeeping.

Prints one line: ``sb3 seconds_per_1000_steps=... steps=... seconds=... threads=...``.
Run it with .bench-venv's python (bench/setup_venv.sh makes it).
"""

from __future__ import annotations

import argparse
import time

import stable_baselines3
import torch
from stable_baselines3.common.callbacks import BaseCallback

from sb3_common import hopper_sac

LEARNING_STARTS = 1_000


class StartClock(BaseCallback):
    """Notes the time when the model has taken ``LEARNING_STARTS`` env steps."""

    def __init__(self) -> None:
        super().__init__()
        self.start: float | None = None

    def _on_step(self) -> bool:
        if self.start is None and self.num_timesteps >= LEARNING_STARTS:
            self.start = time.perf_counter()
        return True


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=3000, help="timed env steps after learning starts")
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--device", default="cpu", help='torch device of the networks, "cpu" or "cuda[:N]"')
    args = parser.parse_args()

    torch.set_num_threads(args.threads)
    model = hopper_sac(seed=args.seed, lr=1e-3, batch_size=100, learning_starts=LEARNING_STARTS, ent_coef=0.2, device=args.device)
    clock = StartClock()
    model.learn(total_timesteps=LEARNING_STARTS + args.steps, callback=clock)
    seconds = time.perf_counter() - clock.start
    assert model.num_timesteps == LEARNING_STARTS + args.steps, model.num_timesteps

    print(
        f"sb3 seconds_per_1000_steps={seconds / args.steps * 1000:.3f} steps={args.steps} "
        f"seconds={seconds:.3f} threads={torch.get_num_threads()} "
        f"sb3={stable_baselines3.__version__} torch={torch.__version__} device={args.device}",
        flush=True,
    )


if __name__ == "__main__":
    main()
