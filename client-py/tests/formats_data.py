"""Small demonstration datasets in the ecosystem's formats, written by the real
libraries from real InvertedPendulum-v5 episodes: a Minari dataset folder (minari's
create_dataset_from_buffers) and the folder imitation's serialize.save writes (with
HuggingFace datasets, see `imitation_folder`). Nothing is downloaded."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ENV = "InvertedPendulum-v5"


@dataclass
class Rollout:
    obs: np.ndarray  # (L + 1, 4): the initial observation first
    acts: np.ndarray  # (L, 1)
    rews: np.ndarray  # (L,)
    terminated: bool
    truncated: bool

    def __len__(self) -> int:
        return len(self.acts)


def rollout(seed: int, policy: str, max_steps: int) -> Rollout:
    """One InvertedPendulum-v5 episode. `zero` actions keep the pole up for 19 to 35
    steps, so a small `max_steps` truncates it; `random` ones topple it in 3 to 5."""
    import gymnasium as gym

    env = gym.make(ENV, max_episode_steps=max_steps)
    env.action_space.seed(seed)
    o, _ = env.reset(seed=seed)
    obs, acts, rews = [o], [], []
    while True:
        a = np.zeros(1, np.float32) if policy == "zero" else env.action_space.sample()
        o, r, terminated, truncated, _ = env.step(a)
        obs.append(o)
        acts.append(a)
        rews.append(r)
        if terminated or truncated:
            break
    env.close()
    return Rollout(np.array(obs), np.array(acts), np.array(rews, np.float64), terminated, truncated)


def minari_folder(
    root: Path,
    name: str,
    episodes: list[Rollout],
    data_format: str = "hdf5",
    obs_width: int | None = None,
    observation_space=None,
) -> Path:
    """A Minari dataset `stirl/test/NAME-v0` under `root` (as MINARI_DATASETS_PATH):
    the folder holding `data/`. With `obs_width`, the spaces are given as Boxes of that
    width instead of the env's (for data that no env made); with `observation_space`,
    that space (the episodes' `obs` then match it, a dict for a Dict space)."""
    import gymnasium as gym
    import minari
    from minari.data_collector import EpisodeBuffer

    buffers = [
        EpisodeBuffer(
            id=i,
            observations=e.obs,
            actions=e.acts,
            rewards=e.rews,
            terminations=np.array([False] * (len(e) - 1) + [e.terminated]),
            truncations=np.array([False] * (len(e) - 1) + [e.truncated]),
        )
        for i, e in enumerate(episodes)
    ]
    spaces = {}
    if obs_width is not None:
        observation_space = gym.spaces.Box(-np.inf, np.inf, (obs_width,), np.float64)
    if observation_space is not None:
        spaces = {
            "observation_space": observation_space,
            "action_space": gym.spaces.Box(-3.0, 3.0, (1,), np.float32),
        }
    else:
        spaces = {"env": gym.make(ENV)}
    saved = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(root)
    try:
        # minari's DataCollector would need jax (minari[create]); buffers need nothing more.
        minari.create_dataset_from_buffers(
            f"stirl/test/{name}-v0",
            buffers,
            algorithm_name="scripted",
            author="stirl tests",
            author_email="tests@stirl.invalid",
            code_permalink="https://stirl.invalid/tests",
            description="test episodes",
            data_format=data_format,
            **spaces,
        )
    finally:
        if saved is None:
            os.environ.pop("MINARI_DATASETS_PATH")
        else:
            os.environ["MINARI_DATASETS_PATH"] = saved
    return root / "stirl" / "test" / f"{name}-v0"


def imitation_folder(
    path: Path,
    episodes: list[Rollout],
    time_limit_infos: bool = True,
    terminal: list[bool] | None = None,
) -> Path:
    """The folder `imitation.data.serialize.save(path, trajs)` writes for these episodes.

    imitation needs PyTorch, which cannot be installed in this project's venv, so this
    writes the same layout with HuggingFace datasets directly, as imitation does:
    `save` is `huggingface_utils.trajectories_to_dataset(trajs).save_to_disk(path)`, and
    `trajectories_to_dict` makes these columns and types: obs (L + 1, d) and acts (L, a)
    arrays, infos as jsonpickle strings, `terminal` one bool per trajectory (True for
    every whole episode, a time-limit end too), rews (L,) float. Stable-Baselines3's
    VecEnvs, which imitation's rollouts step, put `TimeLimit.truncated` in the last
    info; `time_limit_infos=False` leaves every info empty. `terminal` defaults to True
    for each episode (imitation's fragments of an episode have False)."""
    import datasets
    import jsonpickle

    def infos(e: Rollout) -> list[dict]:
        last = {"TimeLimit.truncated": e.truncated} if time_limit_infos else {}
        return [{}] * (len(e) - 1) + [last]

    trajectory_dict = dict(
        obs=[e.obs for e in episodes],
        acts=[e.acts for e in episodes],
        infos=[[jsonpickle.encode(info) for info in infos(e)] for e in episodes],
        terminal=terminal if terminal is not None else [True for _ in episodes],
        rews=[e.rews.astype(np.float32) for e in episodes],
    )
    datasets.Dataset.from_dict(trajectory_dict).save_to_disk(str(path))
    return path
