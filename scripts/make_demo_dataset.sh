#!/usr/bin/env bash
# Regenerates examples/demo/point_maze_expert.npz, the expert trajectory that
# `stirl demo` and the transfer study embed in the binary: one episode of the
# scripted waypoint expert (worker-py/src/stirl_worker/envs_custom/scripted_expert.py)
# on stirl/PointMaze-v0, seed 0. Its states s_1..s_T (the first state is dropped,
# docs/algorithms.md, "Fixed-horizon episodes") are written as a state-only
# (1, T, 4) float32 `obs` array, with its true return as `returns` (1,), the
# format `stirl datasets import` accepts. Rebuild the binary afterwards
# (`cargo build -p stirl`) to embed the new file.
#
# Usage: scripts/make_demo_dataset.sh   (needs a set-up checkout: scripts/setup.sh)
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=examples/demo/point_maze_expert.npz
.venv/bin/python - "$OUT" <<'PY'
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np

from stirl_worker.envs_custom.layouts import MAZE_VARIANTS
from stirl_worker.envs_custom.scripted_expert import WaypointExpert, rollout

out = Path(sys.argv[1])
env_id = "stirl/PointMaze-v0"
ep = rollout(gym.make(f"stirl_worker:{env_id}"), WaypointExpert(MAZE_VARIANTS[env_id]), seed=0)
assert ep["success"], "the scripted expert must end in the goal disc"
states = np.ascontiguousarray(ep["obs"][None, 1:, :], dtype=np.float32)
np.savez(out, obs=states, returns=np.array([ep["return"]]))
print(f"scripted expert on {env_id}, seed 0: return {ep['return']:.2f} over {states.shape[1]} steps, "
      f"final distance to the goal {ep['distance']:.3f} (goal disc radius 0.1)")
print(f"wrote {out}: obs {states.shape} {states.dtype}, {out.stat().st_size} bytes")
PY
