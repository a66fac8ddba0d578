"""stirl rollout worker: steps Gymnasium MuJoCo envs and streams transitions to the server."""

from stirl_worker.envs_custom import register_envs as _register_envs

__version__ = "0.1.0"

PROTOCOL_VERSION = 1

# The stirl/ envs (PointMaze family, broken-leg Ants) join gymnasium.registry on import, so
# gymnasium.make("stirl/...") works and the worker's Hello lists them.
_register_envs()
