"""The SAC actor's forward pass in numpy, and the per-job store of received policies."""

from __future__ import annotations

import json
import logging
import re
import struct
import threading
from dataclasses import dataclass

import numpy as np
from safetensors.numpy import load as load_safetensors

log = logging.getLogger(__name__)

LOG_STD_MIN = -20.0
LOG_STD_MAX = 2.0
_HIDDEN = re.compile(r"^fc(\d+)\.(weight|bias)$")
_HEADS = ("mu.weight", "mu.bias", "log_std.weight", "log_std.bias")


class PolicyError(ValueError):
    """Weights that cannot be turned into an actor, or that do not fit an env."""


@dataclass(frozen=True)
class Actor:
    """MLP trunk (Linear + ReLU per hidden layer) with a tanh-squashed Gaussian head."""

    hidden: tuple[tuple[np.ndarray, np.ndarray], ...]  # (weight [out, in], bias [out])
    mu: tuple[np.ndarray, np.ndarray]
    log_std: tuple[np.ndarray, np.ndarray]
    has_obs_norm: bool = False

    @property
    def obs_dim(self) -> int:
        first = self.hidden[0][0] if self.hidden else self.mu[0]
        return int(first.shape[1])

    @property
    def act_dim(self) -> int:
        return int(self.mu[0].shape[0])

    def check_dims(self, obs_dim: int, act_dim: int, env_id: str = "") -> None:
        if (self.obs_dim, self.act_dim) != (obs_dim, act_dim):
            where = f" of {env_id}" if env_id else ""
            raise PolicyError(
                f"policy weights expect obs_dim={self.obs_dim}, act_dim={self.act_dim}, "
                f"but the env{where} has obs_dim={obs_dim}, act_dim={act_dim}"
            )

    def _heads(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x = np.asarray(obs, dtype=np.float32).reshape(-1, self.obs_dim)
        for w, b in self.hidden:
            x = np.maximum(x @ w.T + b, 0.0)
        mu = x @ self.mu[0].T + self.mu[1]
        log_std = x @ self.log_std[0].T + self.log_std[1]
        return mu, np.clip(log_std, LOG_STD_MIN, LOG_STD_MAX)

    def deterministic(self, obs: np.ndarray) -> np.ndarray:
        """tanh(mu) for a batch of observations [n, obs_dim] -> [n, act_dim]."""
        mu, _ = self._heads(obs)
        return np.tanh(mu)

    def sample(
        self, obs: np.ndarray, rng: np.random.Generator, noise: np.ndarray | None = None
    ) -> np.ndarray:
        """tanh(mu + exp(clamp(log_std)) * noise) for a batch of observations, with
        `noise` standard normal: drawn here unless the caller gives it (correlated
        exploration noise, `stirl_worker.noise`)."""
        mu, log_std = self._heads(obs)
        if noise is None:
            noise = rng.standard_normal(mu.shape)
        return np.tanh(mu + np.exp(log_std) * noise.astype(np.float32))


def _tensor(tensors: dict[str, np.ndarray], name: str, ndim: int) -> np.ndarray:
    if name not in tensors:
        raise PolicyError(f"policy weights lack tensor {name!r}")
    t = np.ascontiguousarray(tensors[name], dtype=np.float32)
    if t.ndim != ndim:
        raise PolicyError(f"tensor {name!r} has shape {t.shape}, expected {ndim} dims")
    return t


def _layer(tensors: dict[str, np.ndarray], prefix: str, in_dim: int | None):
    w = _tensor(tensors, f"{prefix}.weight", 2)
    b = _tensor(tensors, f"{prefix}.bias", 1)
    if b.shape[0] != w.shape[0]:
        raise PolicyError(f"{prefix}.bias has shape {b.shape}, expected ({w.shape[0]},)")
    if in_dim is not None and w.shape[1] != in_dim:
        raise PolicyError(
            f"{prefix}.weight has shape {w.shape}, expected input size {in_dim} "
            "from the previous layer"
        )
    return w, b


def actor_from_tensors(tensors: dict[str, np.ndarray], has_obs_norm: bool = False) -> Actor:
    indices = set()
    for name in tensors:
        m = _HIDDEN.match(name)
        if m:
            indices.add(int(m.group(1)))
        elif name not in _HEADS:
            log.debug("ignoring unknown policy tensor %r", name)
    depth = len(indices)
    if indices != set(range(1, depth + 1)):
        raise PolicyError(f"hidden layers must be fc1..fcK, found fc{sorted(indices)}")
    hidden = []
    in_dim = None
    for k in range(1, depth + 1):
        w, b = _layer(tensors, f"fc{k}", in_dim)
        hidden.append((w, b))
        in_dim = w.shape[0]
    mu = _layer(tensors, "mu", in_dim)
    log_std = _layer(tensors, "log_std", in_dim)
    if log_std[0].shape != mu[0].shape:
        raise PolicyError(
            f"log_std.weight has shape {log_std[0].shape}, mu.weight has {mu[0].shape}"
        )
    return Actor(tuple(hidden), mu, log_std, has_obs_norm)


def load_actor(weights: bytes) -> Actor:
    """Builds an actor from safetensors bytes with PyTorch state_dict names."""
    try:
        tensors = load_safetensors(weights)
    except Exception as e:  # safetensors raises its own error types
        raise PolicyError(f"cannot parse policy weights as safetensors: {e}") from e
    metadata = _metadata(weights)
    return actor_from_tensors(tensors, has_obs_norm="obs_norm" in metadata)


def _metadata(weights: bytes) -> dict[str, str]:
    try:
        (n,) = struct.unpack("<Q", weights[:8])
        header = json.loads(weights[8 : 8 + n])
        return dict(header.get("__metadata__") or {})
    except Exception:
        return {}


@dataclass(frozen=True)
class Policy:
    job_id: str
    version: int
    actor: Actor | None  # None: version 0, act uniformly at random


class PolicyStore:
    """The last few policies received per job; thread-safe. Version 0 means uniform random
    actions. A re-queued task may bring an older version after newer ones, so eviction
    goes by arrival, not by version number."""

    def __init__(self, keep: int = 4) -> None:
        self._keep = keep
        self._by_job: dict[str, dict[int, Policy]] = {}
        self._cond = threading.Condition()
        self._warned_obs_norm: set[str] = set()

    def update(self, job_id: str, version: int, weights: bytes) -> Policy:
        """Stores a PolicyUpdate. Raises PolicyError when the weights are unusable."""
        actor = None
        if version != 0:
            actor = load_actor(weights)
            if actor.has_obs_norm and job_id not in self._warned_obs_norm:
                self._warned_obs_norm.add(job_id)
                log.warning("job %s: policy carries obs_norm metadata, which is ignored", job_id)
        policy = Policy(job_id, version, actor)
        with self._cond:
            versions = self._by_job.setdefault(job_id, {})
            if version == 0:
                versions.clear()
            versions.pop(version, None)  # a re-sent version counts as newly arrived
            versions[version] = policy
            while len(versions) > self._keep:
                del versions[next(iter(versions))]
            self._cond.notify_all()
        return policy

    def latest(self, job_id: str) -> Policy:
        with self._cond:
            versions = self._by_job.get(job_id)
            if not versions:
                return Policy(job_id, 0, None)
            return versions[max(versions)]

    def exact(self, job_id: str, version: int) -> Policy | None:
        with self._cond:
            return self._by_job.get(job_id, {}).get(version)

    def at_least(self, job_id: str, version: int) -> Policy | None:
        """The exact version if held, else the latest one newer than it, else None."""
        with self._cond:
            versions = self._by_job.get(job_id, {})
            if version in versions:
                return versions[version]
            newer = [v for v in versions if v > version]
            if newer:
                return versions[max(newer)]
            if version == 0:
                return Policy(job_id, 0, None)
            return None
