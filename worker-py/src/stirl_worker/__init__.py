"""stirl rollout worker: steps Gymnasium MuJoCo envs and streams transitions to the server."""

__version__ = "0.1.0"

PROTOCOL_VERSION = 1
