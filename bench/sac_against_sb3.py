"""Replays a trace of stirl's SAC updates (target/debug/sac_trace) in Stable-Baselines3's own
`SAC.train` and compares the weights after the last update.

SB3 starts from stirl's initial weights and log α, and trains on the trace's minibatch with the
trace's noise: its replay buffer hands out that minibatch, and the Gaussian's `rsample` adds the
recorded standard normal noise (SB3 draws the actor's sample at s, then at s′, per gradient step,
as stirl does). What is left to differ is the update's arithmetic: the losses, the order of the
three optimiser steps, Adam, and the Polyak step. Prints the largest absolute difference per
variable, and exits 1 when one exceeds --tolerance or more than --share of all elements are not
--close.

Run with .bench-venv's python (bench/setup_venv.sh makes it); bench/sac_against_sb3.sh runs both
sides.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable

import torch
from safetensors.torch import load_file
from stable_baselines3.common.logger import configure
from stable_baselines3.common.type_aliases import ReplayBufferSamples

from sb3_common import hopper_sac

LAYERS = 3  # 256-256: fc1, fc2 and the output layer of each critic


def counterparts(model) -> dict[str, list[tuple[torch.Tensor, Callable[[torch.Tensor], torch.Tensor]]]]:
    """For each of stirl's variable names, SB3's parameters that hold it, each with the view of
    stirl's tensor that lines up with that parameter. A critic variable is one [2, in, out]
    tensor in stirl (twin_q.rs), and a transposed Linear per member in SB3."""
    actor = model.actor
    same = lambda t: t  # noqa: E731
    out = {
        f"actor.{name}.{kind}": [(getattr(layer, kind), same)]
        for name, layer in (("fc1", actor.latent_pi[0]), ("fc2", actor.latent_pi[2]), ("mu", actor.mu), ("log_std", actor.log_std))
        for kind in ("weight", "bias")
    }
    out["log_alpha"] = [(model.log_ent_coef, lambda t: t.reshape(model.log_ent_coef.shape))]
    for prefix, net in (("qf", model.critic), ("qf_target", model.critic_target)):
        for k in range(LAYERS):
            layers = [net.q_networks[m][2 * k] for m in range(2)]
            out[f"{prefix}.fc{k + 1}.weight"] = [(layer.weight, lambda t, m=m: t[m].T) for m, layer in enumerate(layers)]
            out[f"{prefix}.fc{k + 1}.bias"] = [(layer.bias, lambda t, m=m: t[m, 0]) for m, layer in enumerate(layers)]
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("trace", help="the file target/debug/sac_trace wrote")
    # Adam divides by sqrt(v) + eps, so where both sides' gradient is a rounding error its
    # steps may differ by a fraction of lr: a few elements in 1e5 off by up to about 1e-5
    # (the 2026-12-25 run: 1 of 65 536 in actor.fc2.weight, 8.6e-6). A difference in the
    # maths moves nearly every element by about one step (lr = 3e-4).
    parser.add_argument("--tolerance", type=float, default=1e-4, help="largest allowed absolute difference")
    parser.add_argument("--close", type=float, default=1e-6, help="what counts as the same value")
    parser.add_argument("--share", type=float, default=1e-3, help="largest allowed share of elements not --close")
    args = parser.parse_args()

    trace = load_file(args.trace)
    updates = sum(1 for name in trace if name.startswith("eps.pi."))
    batch = trace["batch.obs"].shape[0]
    torch.set_num_threads(1)
    model = hopper_sac(seed=0, lr=3e-4, batch_size=batch, learning_starts=0, ent_coef="auto_1.0")
    model.set_logger(configure(None, []))
    parts = counterparts(model)
    with torch.no_grad():
        for name, pairs in parts.items():
            for param, view in pairs:
                param.copy_(view(trace[f"init.{name}"]))

    samples = ReplayBufferSamples(
        observations=trace["batch.obs"],
        actions=trace["batch.actions"],
        next_observations=trace["batch.next_obs"],
        dones=trace["batch.terminated"].reshape(-1, 1),
        rewards=trace["batch.rewards"].reshape(-1, 1),
    )
    model.replay_buffer.sample = lambda batch_size, env=None: samples
    noise = iter([trace[f"eps.{which}.{k}"] for k in range(updates) for which in ("pi", "next")])

    def recorded_rsample(self, sample_shape=torch.Size()):
        return self.loc + self.scale * next(noise)

    torch.distributions.Normal.rsample = recorded_rsample
    model.train(gradient_steps=updates, batch_size=batch)
    if next(noise, None) is not None:
        sys.exit("SB3 drew less noise than stirl: the updates do not line up")

    worst, off, total = 0.0, 0, 0
    for name, pairs in parts.items():
        diffs = [(param.detach() - view(trace[f"final.{name}"])).abs() for param, view in pairs]
        moved = (trace[f"final.{name}"] - trace[f"init.{name}"]).abs().max().item()
        largest = max(d.max().item() for d in diffs)
        worst, off, total = max(worst, largest), off + sum(int((d > args.close).sum()) for d in diffs), total + sum(d.numel() for d in diffs)
        print(f"{name:24s} max |stirl - sb3| = {largest:.2e}   (moved by up to {moved:.2e})")
    print(f"sac_against_sb3 updates={updates} batch={batch} max_diff={worst:.2e} elements_off_by_more_than_{args.close:g}={off}/{total}")
    if not math.isfinite(worst) or worst > args.tolerance or off > args.share * total:
        sys.exit(1)


if __name__ == "__main__":
    main()
