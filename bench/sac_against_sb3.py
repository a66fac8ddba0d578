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
import sys

import numpy as np
import torch
from safetensors.torch import load_file
from stable_baselines3.common.logger import configure
from stable_baselines3.common.type_aliases import ReplayBufferSamples

from sb3_common import hopper_sac

LAYERS = 3  # 256-256: fc1, fc2 and the output layer of each critic


def sb3_named(model) -> dict[str, torch.Tensor]:
    """SB3's variables under stirl's names (the critics' [2, in, out] layout, as in twin_q.rs)."""
    actor, critic, target = model.actor, model.critic, model.critic_target
    out = {
        "actor.fc1.weight": actor.latent_pi[0].weight,
        "actor.fc1.bias": actor.latent_pi[0].bias,
        "actor.fc2.weight": actor.latent_pi[2].weight,
        "actor.fc2.bias": actor.latent_pi[2].bias,
        "actor.mu.weight": actor.mu.weight,
        "actor.mu.bias": actor.mu.bias,
        "actor.log_std.weight": actor.log_std.weight,
        "actor.log_std.bias": actor.log_std.bias,
        "log_alpha": model.log_ent_coef.reshape(1),
    }
    for prefix, net in (("qf", critic), ("qf_target", target)):
        for k in range(LAYERS):
            members = [net.q_networks[m][2 * k] for m in range(2)]
            out[f"{prefix}.fc{k + 1}.weight"] = torch.stack([layer.weight.T for layer in members])
            out[f"{prefix}.fc{k + 1}.bias"] = torch.stack([layer.bias.reshape(1, -1) for layer in members])
    return out


def load_stirl(model, trace: dict[str, torch.Tensor]) -> None:
    """Copies the trace's `init.*` into SB3's networks."""
    actor, critic, target = model.actor, model.critic, model.critic_target
    with torch.no_grad():
        for i, layer in ((1, actor.latent_pi[0]), (2, actor.latent_pi[2])):
            layer.weight.copy_(trace[f"init.actor.fc{i}.weight"])
            layer.bias.copy_(trace[f"init.actor.fc{i}.bias"])
        for name in ("mu", "log_std"):
            getattr(actor, name).weight.copy_(trace[f"init.actor.{name}.weight"])
            getattr(actor, name).bias.copy_(trace[f"init.actor.{name}.bias"])
        for prefix, net in (("qf", critic), ("qf_target", target)):
            for k in range(LAYERS):
                for m in range(2):
                    layer = net.q_networks[m][2 * k]
                    layer.weight.copy_(trace[f"init.{prefix}.fc{k + 1}.weight"][m].T)
                    layer.bias.copy_(trace[f"init.{prefix}.fc{k + 1}.bias"][m, 0])
        model.log_ent_coef.copy_(trace["init.log_alpha"].reshape(model.log_ent_coef.shape))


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
    load_stirl(model, trace)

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
    for name, got in sb3_named(model).items():
        want = trace[f"final.{name}"]
        moved = (want - trace[f"init.{name}"]).abs().max().item()
        diff = (got.detach() - want).abs()
        worst, off, total = max(worst, diff.max().item()), off + int((diff > args.close).sum()), total + diff.numel()
        print(f"{name:24s} max |stirl - sb3| = {diff.max().item():.2e}   (moved by up to {moved:.2e})")
    print(f"sac_against_sb3 updates={updates} batch={batch} max_diff={worst:.2e} elements_off_by_more_than_{args.close:g}={off}/{total}")
    if not np.isfinite(worst) or worst > args.tolerance or off > args.share * total:
        sys.exit(1)


if __name__ == "__main__":
    main()
