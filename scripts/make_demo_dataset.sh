#!/usr/bin/env bash
# Regenerates examples/demo/point_maze_expert.npz, the expert trajectory that
# `stirl demo` embeds in the binary, with the project's own jobs:
#   1. `stirl run examples/sac/point_maze_expert.toml` trains the SAC expert;
#   2. `stirl run examples/collect/point_maze.toml` (its EXPERT_JOB_ID filled in)
#      rolls the expert's best checkpoint out into a 1-trajectory dataset;
#   3. its states s_1..s_T (obs[:, 1:], what an irl job learns from; the first
#      state is dropped, ALGORITHMS.md §3) are written as a state-only (1, T, 4)
#      `obs` array, the format `stirl datasets import` accepts.
# Whatever the two examples say (budget, alpha, seed) is used as it is. Rebuild
# the binary afterwards (`cargo build -p stirl`) to embed the new file.
#
# Usage: scripts/make_demo_dataset.sh [DATA_DIR]   (default: a fresh temporary folder)
# Needs a set-up checkout (scripts/setup.sh).
set -euo pipefail
cd "$(dirname "$0")/.."
export PATH="$PWD/.venv/bin:$PATH"
STIRL=target/debug/stirl
OUT=examples/demo/point_maze_expert.npz
DATA_DIR="${1:-$(mktemp -d -t stirl-demo-dataset.XXXXXX)}"
mkdir -p "$DATA_DIR"
echo "make_demo_dataset: data folder $DATA_DIR" >&2

source scripts/lib/jobs.sh

run_job examples/sac/point_maze_expert.toml expert
expert=$(job_id expert)
sed "s/EXPERT_JOB_ID/$expert/" examples/collect/point_maze.toml >"$DATA_DIR/collect.toml"
run_job "$DATA_DIR/collect.toml" collect
dataset=$(dataset_id collect)

python - "$DATA_DIR" "$expert" "$dataset" "$OUT" <<'EOF'
import json, sys
from pathlib import Path

import gymnasium as gym
import numpy as np

data, expert, dataset, out = Path(sys.argv[1]), sys.argv[2], sys.argv[3], sys.argv[4]
run = data / "runs" / expert
best = (run / "checkpoints" / "best.txt").read_text().strip()
best_step = int(best.removeprefix("step-"))
evals = [m for m in map(json.loads, (run / "metrics.jsonl").read_text().splitlines()) if m["tag"] == "eval/success_rate"]
at_best = next(m["value"] for m in reversed(evals) if m["step"] == best_step)
print(f"expert {expert}: eval success rate {evals[-1]['value']:.0%} at the end, "
      f"{at_best:.0%} at its best checkpoint {best} (the one rolled out)")

meta = json.loads((data / "datasets" / f"{dataset}.json").read_text())
d = np.load(data / "datasets" / f"{dataset}.npz")
obs = d["obs"].astype(np.float32)  # (1, T+1, 4): s_0..s_T
goal = gym.make("stirl_worker:stirl/PointMaze-v0").unwrapped.goal
distance = float(np.linalg.norm(obs[0, -1, :2] - goal))
print(f"trajectory {dataset}: return {meta['returns'][0]:.2f} over {obs.shape[1] - 1} steps, "
      f"final distance to the goal {distance:.3f} (success radius 0.05)")
states = np.ascontiguousarray(obs[:, 1:, :])
np.savez(out, obs=states)
print(f"wrote {out}: obs {states.shape} {states.dtype}, {Path(out).stat().st_size} bytes")
EOF
