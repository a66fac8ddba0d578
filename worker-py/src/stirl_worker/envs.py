"""Making Gymnasium envs, checking their spaces, and mapping [-1, 1] actions onto them."""

from __future__ import annotations

import math
from dataclasses import dataclass

import gymnasium as gym
import numpy as np


class EnvError(ValueError):
    """An env that cannot be made or whose spaces the worker does not support."""


def registry_env_ids() -> list[str]:
    return sorted(gym.registry.keys())


@dataclass(frozen=True)
class EnvInfo:
    env_id: str
    obs_dim: int
    act_dim: int
    act_low: np.ndarray  # float64 [act_dim]
    act_high: np.ndarray
    max_episode_steps: int  # 0 when the env has no TimeLimit


def make_env(env_id: str, max_episode_steps: int | None = None) -> tuple[gym.Env, EnvInfo]:
    """gymnasium.make(env_id) plus a check that both spaces are finite-bounded Boxes.
    A Dict observation of Boxes (Gymnasium-Robotics' goal envs) is presented flat."""
    kwargs = {} if max_episode_steps is None else {"max_episode_steps": max_episode_steps}
    try:
        env = gym.make(env_id, **kwargs)
    except Exception as e:
        raise EnvError(f"cannot make env {env_id!r}: {type(e).__name__}: {e}") from e
    if is_dict_of_boxes(env.observation_space):
        # gymnasium.spaces.flatten's order (the Dict's keys in order), which is the
        # order `stirl datasets import` flattens a Dict-observation dataset in.
        env = gym.wrappers.FlattenObservation(env)
    try:
        info = describe_env(env_id, env)
    except EnvError:
        env.close()
        raise
    return env, info


def is_dict_of_boxes(space: gym.Space) -> bool:
    """A Dict space whose leaves, at any depth, are all Boxes."""
    if isinstance(space, gym.spaces.Dict):
        return all(
            is_dict_of_boxes(s) or isinstance(s, gym.spaces.Box) for s in space.spaces.values()
        )
    return False


def describe_env(env_id: str, env: gym.Env) -> EnvInfo:
    obs_space, act_space = env.observation_space, env.action_space
    if not isinstance(obs_space, gym.spaces.Box):
        raise EnvError(f"env {env_id!r} has observation space {obs_space}, only Box is supported")
    if not isinstance(act_space, gym.spaces.Box):
        raise EnvError(f"env {env_id!r} has action space {act_space}, only Box is supported")
    low = np.asarray(act_space.low, dtype=np.float64).reshape(-1)
    high = np.asarray(act_space.high, dtype=np.float64).reshape(-1)
    if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high))):
        raise EnvError(f"env {env_id!r} has an unbounded action space {act_space}")
    spec = env.spec
    steps = spec.max_episode_steps if spec is not None else None
    return EnvInfo(
        env_id=env_id,
        obs_dim=int(math.prod(obs_space.shape)),
        act_dim=int(low.shape[0]),
        act_low=low,
        act_high=high,
        max_episode_steps=int(steps or 0),
    )


def rescale_action(action: np.ndarray, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """Maps an action in [-1, 1] onto [low, high]: low + (a + 1) / 2 * (high - low)."""
    a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
    return low + (a + 1.0) * 0.5 * (high - low)


def flat_obs(obs) -> np.ndarray:
    return np.asarray(obs, dtype=np.float64).reshape(-1)


@dataclass
class EnvSlot:
    """One env plus the state of its running episode."""

    env: gym.Env
    seed: int
    obs: np.ndarray | None = None  # None until the first reset
    episode_return: float = 0.0
    episode_length: int = 0  # real env steps of the running episode
    # Fixed-horizon COLLECT (Assign.horizon > 0): steps of the running episode, absorbing
    # ones included, and whether the env has terminated (the episode is absorbing).
    horizon_steps: int = 0
    absorbing: bool = False
    # The running episode's last exploration noise (stirl_worker.noise); None at its start.
    noise: np.ndarray | None = None

    def ensure_reset(self) -> np.ndarray:
        if self.obs is None:
            obs, _ = self.env.reset(seed=self.seed)
            self.obs = flat_obs(obs)
        return self.obs

    def reset(self) -> None:
        obs, _ = self.env.reset()
        self.obs = flat_obs(obs)
        self.episode_return = 0.0
        self.episode_length = 0
        self.horizon_steps = 0
        self.absorbing = False
        self.noise = None


class EnvPool:
    """Collect envs cached per (job_id, env_id), so a re-assignment continues its episodes.

    Only the most recently used `capacity` keys are kept; older ones are closed.
    """

    def __init__(self, capacity: int = 2, max_episode_steps: int | None = None) -> None:
        self._capacity = capacity
        self._max_episode_steps = max_episode_steps  # test hook; None: the env's own limit
        self._slots: dict[tuple[str, str, int | None], list[EnvSlot]] = {}
        self._info: dict[tuple[str, str, int | None], EnvInfo] = {}

    def make(self, env_id: str, max_episode_steps: int | None = None) -> tuple[gym.Env, EnvInfo]:
        """make_env with `max_episode_steps` if given, else the pool's own (test) limit."""
        steps = self._max_episode_steps if max_episode_steps is None else max_episode_steps
        return make_env(env_id, steps)

    def get(
        self,
        job_id: str,
        env_id: str,
        num_envs: int,
        seed: int,
        max_episode_steps: int | None = None,
    ):
        """Returns (slots, info) with exactly num_envs slots; new env i gets seed + i.

        Envs made with a `max_episode_steps` (a COLLECT horizon) are cached apart from
        the others of the same job and env id."""
        key = (job_id, env_id, max_episode_steps)
        slots = self._slots.pop(key, [])
        info = self._info.pop(key, None)
        try:
            while len(slots) < num_envs:
                env, info = self.make(env_id, max_episode_steps)
                slots.append(EnvSlot(env, seed + len(slots)))
        except EnvError:
            for slot in slots:
                slot.env.close()
            raise
        for extra in slots[num_envs:]:
            extra.env.close()
        slots = slots[:num_envs]
        self._slots[key], self._info[key] = slots, info
        while len(self._slots) > self._capacity:
            oldest = next(iter(self._slots))
            self._close_key(oldest)
        return slots, info

    def _close_key(self, key) -> None:
        for slot in self._slots.pop(key, []):
            slot.env.close()
        self._info.pop(key, None)

    def close(self) -> None:
        for key in list(self._slots):
            self._close_key(key)
