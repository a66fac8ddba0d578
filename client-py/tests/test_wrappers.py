"""`LearnedReward` on a toy env whose observations are known in advance: the reward is
`reward(s_{t+1})` (or `reward(s_t)` with pairing="current"), the env's own reward is in
`info["original_env_rew"]`, and everything else passes through. The same on a real
PointMaze env and a trained reward is in test_checkpoints_e2e.py."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from stirl.wrappers import LearnedReward


class Counter(gym.Env):
    """Observation t at step t; the env's reward is -t; ends after 3 steps."""

    observation_space = gym.spaces.Box(-np.inf, np.inf, (1,))
    action_space = gym.spaces.Box(-1.0, 1.0, (1,))

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.array([0.0]), {"start": True}

    def step(self, action):
        self.t += 1
        return np.array([float(self.t)]), -float(self.t), False, self.t == 3, {"t": self.t}


def score(obs):
    return 10.0 * obs[0] + 1.0


@pytest.mark.parametrize("pairing, scored", [("next", [1, 2, 3]), ("current", [0, 1, 2])])
def test_the_learned_reward_replaces_the_env_s_and_the_true_one_stays_in_info(pairing, scored):
    env = LearnedReward(Counter(), score, pairing=pairing)
    obs, info = env.reset(seed=0)
    assert obs.tolist() == [0.0] and info == {"start": True}
    rows = []
    while True:
        obs, reward, terminated, truncated, info = env.step(np.zeros(1))
        rows.append((reward, info["original_env_rew"], info["t"], truncated))
        if terminated or truncated:
            break
    assert rows == [(10.0 * s + 1.0, -t, t, t == 3) for t, s in zip([1, 2, 3], scored, strict=True)]
    assert isinstance(rows[0][0], float)


def test_an_unknown_pairing_is_refused():
    with pytest.raises(ValueError, match=r"pairing must be one of \('next', 'current'\)"):
        LearnedReward(Counter(), score, pairing="previous")


class GoalCounter(Counter):
    """Counter's observation as a goal env's Dict: {"t": [t], "goal": [5, 6]}."""

    observation_space = gym.spaces.Dict(
        {"t": Counter.observation_space, "goal": gym.spaces.Box(-np.inf, np.inf, (2,))}
    )

    def reset(self, *, seed=None, options=None):
        obs, info = super().reset(seed=seed)
        return {"t": obs, "goal": np.array([5.0, 6.0])}, info

    def step(self, action):
        obs, *rest = super().step(action)
        return {"t": obs, "goal": np.array([5.0, 6.0])}, *rest


def test_a_dict_observation_is_scored_flat_in_gymnasiums_order():
    seen = []
    env = LearnedReward(GoalCounter(), lambda obs: seen.append(obs.tolist()) or 0.0)
    env.reset(seed=0)
    obs, *_ = env.step(np.zeros(1))
    assert obs["t"].tolist() == [1.0]  # the env's own observation, unchanged
    assert seen == [[5.0, 6.0, 1.0]]  # "goal" sorts before "t"
