"""stirl's own Gymnasium envs: the PointMaze family and the broken-leg Ants (docs/algorithms.md §9).

`register_envs()` adds them to `gymnasium.registry` under the `stirl/` namespace. It is called
on `import stirl_worker`, so `gymnasium.make("stirl/PointMaze-v0")` works after that import (or,
without it, as `gymnasium.make("stirl_worker:stirl/PointMaze-v0")`). Registration only stores
entry-point strings; mujoco and the env modules load on the first `make`.
"""

from __future__ import annotations

import gymnasium as gym

from stirl_worker.envs_custom.layouts import MAZE_VARIANTS

MAZE_MAX_STEPS = 100
ANT_MAX_STEPS = 1000  # as Ant-v5

# Broken legs per id, by leg number (the N in hip_N/ankle_N); see ant_broken.py for the mapping.
ANT_BROKEN_LEGS: dict[str, tuple[int, ...]] = {
    "stirl/AntBroken1-v0": (3,),  # back-right
    "stirl/AntBroken2-v0": (2, 3),  # both back legs
    "stirl/AntBroken3-v0": (2, 3, 4),  # all but front-left
}

MAZE_IDS: tuple[str, ...] = tuple(MAZE_VARIANTS)
ANT_IDS: tuple[str, ...] = tuple(ANT_BROKEN_LEGS)
ENV_IDS: tuple[str, ...] = MAZE_IDS + ANT_IDS


def register_envs() -> None:
    """Registers every stirl env id that is not registered yet (idempotent)."""
    for env_id in MAZE_IDS:
        if env_id not in gym.registry:
            gym.register(
                id=env_id,
                entry_point="stirl_worker.envs_custom.point_maze:PointMazeEnv",
                max_episode_steps=MAZE_MAX_STEPS,
                kwargs={"variant": env_id},
            )
    for env_id, legs in ANT_BROKEN_LEGS.items():
        if env_id not in gym.registry:
            gym.register(
                id=env_id,
                entry_point="stirl_worker.envs_custom.ant_broken:BrokenAntEnv",
                max_episode_steps=ANT_MAX_STEPS,
                kwargs={"broken_legs": legs},
            )


__all__ = ["ANT_BROKEN_LEGS", "ANT_IDS", "ENV_IDS", "MAZE_IDS", "register_envs"]
