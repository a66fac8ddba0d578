"""A checkpoint's SAC actor as a numpy policy with Stable-Baselines3's `predict`.

`policy.safetensors` is the actor's PyTorch state_dict (docs/algorithms.md §2):
`fc1 … fcK` (Linear + ReLU each), then the heads `mu` and `log_std`; the action is
`tanh(mu)`, or `tanh(mu + exp(clamp(log_std, -20, 2)) · ε)` when sampled. The
arithmetic is float32, as on the server and in the worker."""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from safetensors.numpy import load as load_safetensors

from stirl import checkpoints, observations
from stirl.checkpoints import CheckpointError

if TYPE_CHECKING:
    from stirl.client import Client

POLICY_FILE = "policy.safetensors"
LOG_STD_RANGE = (-20.0, 2.0)
_HIDDEN = re.compile(r"^fc(\d+)\.weight$")

Layer = tuple[np.ndarray, np.ndarray]  # (weight [out, in], bias [out])


def linear_layers(
    tensors: dict[str, np.ndarray], names: list[str], label: str, in_dim: int | None = None
) -> list[Layer]:
    """`name.weight` and `name.bias` for each name, each layer's input the previous one's
    output (the first one's `in_dim`, when known). Shared with the reward net, whose
    layers are named the same way."""
    layers: list[Layer] = []
    for name in names:
        try:
            w = np.ascontiguousarray(tensors[f"{name}.weight"], dtype=np.float32)
            b = np.ascontiguousarray(tensors[f"{name}.bias"], dtype=np.float32)
        except KeyError as e:
            raise CheckpointError(f"{label}: no tensor {e.args[0]}") from None
        if w.ndim != 2 or b.shape != (w.shape[0],):
            raise CheckpointError(f"{label}: {name} has weight {w.shape} and bias {b.shape}")
        if in_dim is not None and w.shape[1] != in_dim:
            raise CheckpointError(
                f"{label}: {name}.weight is {w.shape}, but its input is {in_dim} wide"
            )
        layers.append((w, b))
        in_dim = w.shape[0]
    return layers


class Policy:
    """`predict(obs)` as in SB3: one observation `(obs_dim,)` gives one action
    `(act_dim,)`, a batch `(n, obs_dim)` gives `(n, act_dim)`, returned as
    `(action, None)` (no recurrent state). Actions are in [-1, 1], the actor's own
    range, unless the policy was loaded with the env's `action_space`: then they are
    mapped onto [low, high] as the worker does, ready for `env.step`. Loaded with a
    gymnasium Dict `observation_space`, it also takes that env's Dict observations, one
    or a batch `{key: (n, ...)}`, flat in the worker's order (stirl.observations)."""

    def __init__(
        self,
        tensors: dict[str, np.ndarray],
        label: str,
        action_space: Any = None,
        seed: int | None = None,
        observation_space: Any = None,
    ):
        depth = sum(1 for name in tensors if _HIDDEN.match(name))
        trunk = [f"fc{k}" for k in range(1, depth + 1)]
        self.hidden = linear_layers(tensors, trunk, label)
        width = self.hidden[-1][0].shape[0] if self.hidden else None
        self.mu, self.log_std = linear_layers(tensors, ["mu"], label, width) + linear_layers(
            tensors, ["log_std"], label, width
        )
        if self.log_std[0].shape != self.mu[0].shape:
            raise CheckpointError(
                f"{label}: log_std is {self.log_std[0].shape}, mu {self.mu[0].shape}"
            )
        self.obs_dim = int((self.hidden[0] if self.hidden else self.mu)[0].shape[1])
        self.act_dim = int(self.mu[0].shape[0])
        self.bounds = None
        if action_space is not None:
            low = np.asarray(action_space.low, dtype=np.float64).reshape(-1)
            high = np.asarray(action_space.high, dtype=np.float64).reshape(-1)
            if low.shape != (self.act_dim,):
                raise ValueError(
                    f"action_space has {low.size} dims; the policy acts in {self.act_dim}"
                )
            self.bounds = (low, high)
        self.rng = np.random.default_rng(seed)
        self.observation_space = observation_space

    def __repr__(self) -> str:
        widths = [w.shape[0] for w, _ in self.hidden]
        return f"stirl.Policy(obs_dim={self.obs_dim}, hidden={widths}, act_dim={self.act_dim})"

    def _heads(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        for w, b in self.hidden:
            x = np.maximum(x @ w.T + b, 0.0)
        mu = x @ self.mu[0].T + self.mu[1]
        log_std = np.clip(x @ self.log_std[0].T + self.log_std[1], *LOG_STD_RANGE)
        return mu, log_std

    def squashed(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
        """Actions in [-1, 1] for a batch `(n, obs_dim)`: tanh(mu), or a sample."""
        mu, log_std = self._heads(np.asarray(obs, dtype=np.float32).reshape(-1, self.obs_dim))
        if deterministic:
            return np.tanh(mu)
        noise = self.rng.standard_normal(mu.shape).astype(np.float32)
        return np.tanh(mu + np.exp(log_std) * noise)

    def predict(
        self,
        observation: Any,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, None]:
        obs = self._flat(observation)
        if obs.shape[-1:] != (self.obs_dim,) or obs.ndim > 2:
            raise ValueError(
                f"expected obs of shape ({self.obs_dim},) or (n, {self.obs_dim}), got {obs.shape}"
            )
        action = self.squashed(obs, deterministic)
        if self.bounds is not None:
            low, high = self.bounds
            action = low + (action.astype(np.float64) + 1.0) * 0.5 * (high - low)
        return (action[0] if obs.ndim == 1 else action), None

    def _flat(self, observation: Any) -> np.ndarray:
        if not isinstance(observation, dict):
            return np.asarray(observation)
        if not hasattr(self.observation_space, "spaces"):
            raise ValueError(
                "a Dict observation needs the env's space: "
                "load_policy(..., observation_space=env.observation_space)"
            )
        single = observations.is_single(self.observation_space, observation)
        batch = observations.one_row(observation) if single else observation
        flat = observations.flat_rows(self.observation_space, batch)
        return flat[0] if single else flat


def load_policy(
    source: str | os.PathLike,
    action_space: Any = None,
    seed: int | None = None,
    client: Client | None = None,
    observation_space: Any = None,
) -> Policy:
    """The actor of a checkpoint: a folder holding policy.safetensors, the file itself,
    or a job on the server (`JOB` for its best checkpoint, `JOB/FOLDER`), fetched with
    `client` (default: `stirl.Client()` from the STIRL_* environment). `action_space`
    (e.g. `env.action_space`) makes `predict` return env-scale actions; `seed` seeds the
    sampling of `predict(obs, deterministic=False)`; a Dict `observation_space` (e.g.
    `env.observation_space` of a goal env) lets `predict` take its Dict observations."""
    if os.path.isfile(source):
        label, data = str(source), Path(source).read_bytes()
    else:
        ckpt = checkpoints.read(source, (POLICY_FILE,), client)
        label, data = f"{ckpt.label}/{POLICY_FILE}", ckpt.files[POLICY_FILE]
    try:
        tensors = load_safetensors(data)
    except Exception as e:  # safetensors raises its own error types
        raise CheckpointError(f"{label}: not a safetensors file: {e}") from None
    return Policy(tensors, label, action_space, seed, observation_space)
