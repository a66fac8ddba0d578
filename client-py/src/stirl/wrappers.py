"""`LearnedReward`: a Gymnasium env whose reward is a learned one, so that any RL library
(Stable-Baselines3, CleanRL, ...) can train on a stirl reward. Needs gymnasium
(`pip install 'stirl-client[gym]'`)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

try:
    import gymnasium as gym
except ImportError as e:  # the client itself does not need gymnasium
    raise ImportError("stirl.wrappers needs gymnasium: pip install 'stirl-client[gym]'") from e

# imitation's RewardVecEnvWrapper keeps the env's own reward under this key too.
ORIGINAL_REWARD_KEY = "original_env_rew"
# The two states a step's reward can be scored on, named as `stirl reward-report
# --pairing` names them: the state arrived at, or the state the action was taken in.
PAIRINGS = ("next", "current")


class LearnedReward(gym.Wrapper):
    """Replaces each step's reward with `reward(s)`, a state-only reward such as
    `stirl.load_reward(...)`, and keeps the env's own reward in
    `info["original_env_rew"]`. Termination, truncation and observations are the
    env's own.

    `pairing="next"` (the default) scores the observation the step returns, s_{t+1}.
    `pairing="current"` scores the one the action was taken in, s_t: that is what a
    stirl transfer job trains on (the server relabels SAC's batches with r_θ(s_t),
    docs/algorithms.md §2, "Relabelling"). A Dict observation is scored flat, in
    gymnasium.spaces.flatten's order, as stirl's worker presents such an env."""

    def __init__(self, env: gym.Env, reward: Callable[[np.ndarray], Any], pairing: str = "next"):
        super().__init__(env)
        if pairing not in PAIRINGS:
            raise ValueError(f"pairing must be one of {PAIRINGS}, got {pairing!r}")
        self.learned_reward = reward
        self.pairing = pairing
        self._obs: Any = None

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        self._obs = obs
        return obs, info

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        obs, env_reward, terminated, truncated, info = self.env.step(action)
        scored = obs if self.pairing == "next" else self._obs
        self._obs = obs
        if isinstance(self.observation_space, gym.spaces.Dict):
            scored = gym.spaces.flatten(self.observation_space, scored)
        reward = float(np.asarray(self.learned_reward(scored)).reshape(()))
        return obs, reward, terminated, truncated, {**info, ORIGINAL_REWARD_KEY: env_reward}
