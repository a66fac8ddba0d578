"""A checkpoint's learned reward `r_θ(s)` as a numpy function, computed as the server
computes it (server/src/irl/nets.rs RewardNet, server/src/irl/obs_norm.rs), in float32:

1. `s ← (s - mean) / max(std, 1e-6)` when the manifest has `reward.obs_norm`;
2. `s ← s[inputs]` when it has `reward.inputs` (after normalising the whole state);
3. `fc1` (no activation), `fc2` + ReLU, `fc3`;
4. the bound `reward.bound`: `clamp(x, -10, 10)`, or `10 · tanh(x / 10)`; a manifest
   without the field is read as clamp (docs/configuration.md, "Learned rewards")."""

from __future__ import annotations

import os
from typing import TYPE_CHECKING, Any

import numpy as np
from safetensors.numpy import load as load_safetensors

from stirl import checkpoints
from stirl.checkpoints import MANIFEST, CheckpointError
from stirl.policy import linear_layers

if TYPE_CHECKING:
    from stirl.client import Client

REWARD_FILE = "reward.safetensors"
BOUND = np.float32(10.0)
MIN_STD = np.float32(1e-6)
LAYERS = ["fc1", "fc2", "fc3"]


def _clamp(x: np.ndarray) -> np.ndarray:
    return np.clip(x, -BOUND, BOUND)


def _tanh(x: np.ndarray) -> np.ndarray:
    return np.tanh(x / BOUND) * BOUND


BOUNDS = {"clamp": _clamp, "tanh": _tanh}


class RewardFunction:
    """`r(obs)`: rewards of states `(..., obs_dim)`, shape `(...)`: a float32 array, 0-d
    for one state. `manifest` is the checkpoint's manifest.json."""

    def __init__(self, manifest: dict[str, Any], tensors: dict[str, np.ndarray], label: str):
        self.manifest = manifest
        reward = manifest.get("reward")
        if not isinstance(reward, dict):
            raise CheckpointError(f"{label}: the manifest describes no learned reward")
        self.obs_dim = int(manifest["obs_dim"])
        self.bound = reward.get("bound", "clamp")
        if self.bound not in BOUNDS:
            raise CheckpointError(
                f"{label}: unknown reward bound `{self.bound}`; expected clamp or tanh"
            )
        self.inputs = reward.get("inputs")
        if self.inputs is not None and any(not 0 <= k < self.obs_dim for k in self.inputs):
            raise CheckpointError(
                f"{label}: reward inputs {self.inputs} reach past {self.obs_dim}-wide observations"
            )
        self.norm = None
        if "obs_norm" in reward:
            mean = np.asarray(reward["obs_norm"]["mean"], dtype=np.float32)
            std = np.maximum(np.asarray(reward["obs_norm"]["std"], dtype=np.float32), MIN_STD)
            if mean.shape != (self.obs_dim,) or std.shape != (self.obs_dim,):
                raise CheckpointError(
                    f"{label}: obs_norm holds {mean.size} means and {std.size} stds for "
                    f"{self.obs_dim}-wide observations"
                )
            self.norm = (mean, std)
        extra = sorted(set(tensors) - {f"{n}.{p}" for n in LAYERS for p in ("weight", "bias")})
        if extra:
            raise CheckpointError(
                f"{label}: holds `{extra[0]}`, which the reward net (fc1, fc2, fc3) does not have"
            )
        width = len(self.inputs) if self.inputs is not None else self.obs_dim
        self.layers = linear_layers(tensors, LAYERS, label, width)
        if self.layers[-1][0].shape[0] != 1:
            raise CheckpointError(
                f"{label}: fc3 gives {self.layers[-1][0].shape[0]} outputs, not 1"
            )

    def __repr__(self) -> str:
        r = self.manifest["reward"]
        return (
            f"stirl.RewardFunction({r.get('algorithm')}, {self.manifest.get('env')}, "
            f"bound={self.bound}, obs_norm={self.norm is not None}, inputs={self.inputs})"
        )

    def __call__(self, obs: Any) -> np.ndarray:
        x = np.asarray(obs, dtype=np.float32)
        if x.shape[-1:] != (self.obs_dim,):
            raise ValueError(f"expected states of width {self.obs_dim}, got shape {x.shape}")
        if self.norm is not None:
            x = (x - self.norm[0]) / self.norm[1]
        if self.inputs is not None:
            x = x[..., self.inputs]
        (w1, b1), (w2, b2), (w3, b3) = self.layers
        h = x @ w1.T + b1
        h = np.maximum(h @ w2.T + b2, 0.0)
        return BOUNDS[self.bound]((h @ w3.T + b3)[..., 0])


def load_reward(source: str | os.PathLike, client: Client | None = None) -> RewardFunction:
    """The learned reward of an IRL checkpoint: a folder holding reward.safetensors and
    manifest.json, or a job on the server (`JOB` for its best checkpoint, `JOB/FOLDER`),
    fetched with `client` (default: `stirl.Client()` from the STIRL_* environment)."""
    ckpt = checkpoints.read(source, (REWARD_FILE, MANIFEST), client)
    try:
        tensors = load_safetensors(ckpt.files[REWARD_FILE])
    except Exception as e:  # safetensors raises its own error types
        raise CheckpointError(f"{ckpt.label}/{REWARD_FILE}: not a safetensors file: {e}") from None
    return RewardFunction(ckpt.manifest(), tensors, ckpt.label)
