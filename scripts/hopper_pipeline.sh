#!/usr/bin/env bash
# The Hopper-v5 IRL pipeline, end to end with the project's own jobs:
#   1. SAC expert: examples/sac/hopper.toml with total_env_steps = $EXPERT_STEPS;
#   2. 16 deterministic expert trajectories: examples/collect/hopper.toml;
#   3. ST-IRL-WC from 1 of them: examples/irl/hopper_st_irl.toml (f-IRL's settings)
#      with irl.iterations = $IRL_ITERATIONS.
# It ends with one summary: the expert's eval return, the dataset's mean return, the
# IRL job's eval ratio (best and last), and each phase's budget and wall-clock.
# The defaults are the real budgets (rl-zoo's 1M expert steps, the paper's 200
# iterations): days on a CPU box. docs/measurements.md ("The Hopper-v5 IRL pipeline")
# has a run at a shorter budget.
#
# Usage: [EXPERT_STEPS=N] [IRL_ITERATIONS=N] scripts/hopper_pipeline.sh [DATA_DIR]
# Needs a set-up checkout (scripts/setup.sh).
set -euo pipefail
cd "$(dirname "$0")/.."
export PATH="$PWD/.venv/bin:$PATH"
STIRL=target/debug/stirl
EXPERT_STEPS="${EXPERT_STEPS:-1000000}"
IRL_ITERATIONS="${IRL_ITERATIONS:-200}"
DATA_DIR="${1:-$(mktemp -d -t stirl-hopper.XXXXXX)}"
mkdir -p "$DATA_DIR"
echo "hopper_pipeline: data folder $DATA_DIR, expert $EXPERT_STEPS steps, ST-IRL $IRL_ITERATIONS iterations" >&2
source scripts/lib/jobs.sh

sed "s/^total_env_steps = .*/total_env_steps = $EXPERT_STEPS/" examples/sac/hopper.toml >"$DATA_DIR/expert.toml"
run_job "$DATA_DIR/expert.toml" expert
expert=$(job_id expert)
sed "s/EXPERT_JOB_ID/$expert/" examples/collect/hopper.toml >"$DATA_DIR/collect.toml"
run_job "$DATA_DIR/collect.toml" collect
dataset=$(dataset_id collect)
sed -e "s/DATASET_ID/$dataset/" -e "s/^iterations = .*/iterations = $IRL_ITERATIONS/" \
  examples/irl/hopper_st_irl.toml >"$DATA_DIR/irl.toml"
run_job "$DATA_DIR/irl.toml" irl
irl=$(job_id irl)

python - "$DATA_DIR" "$expert" "$dataset" "$irl" <<'PY'
import json, re, sys
from pathlib import Path

data, expert, dataset, irl = Path(sys.argv[1]), *sys.argv[2:]

def evals(job, tag):
    rows = (json.loads(line) for line in (data / "runs" / job / "metrics.jsonl").read_text().splitlines())
    return [(r["step"], r["value"]) for r in rows if r["tag"] == tag]

def wall(name):
    """The wall-clock on the summary's first line: "job <id> (<name>) succeeded in <N> s[: <reason>]"."""
    line = next(l for l in (data / f"{name}.out").read_text().splitlines() if l.startswith("job "))
    return re.search(r" in (\d+ s)", line).group(1)

returns = evals(expert, "eval/return")
print(f"expert  {expert}: {returns[-1][0]} env steps, eval return {returns[-1][1]:.1f} at the end, "
      f"best {max(v for _, v in returns):.1f} ({wall('expert')})")
meta = json.loads((data / "datasets" / f"{dataset}.json").read_text())
print(f"dataset {dataset}: {len(meta['returns'])} trajectories, mean return {meta['mean_return']:.1f} ({wall('collect')})")
ratio = evals(irl, "eval/expert_ratio")
ret = evals(irl, "eval/return")
best = max(range(len(ratio)), key=lambda i: ratio[i][1])
print(f"st-irl  {irl}: {ratio[-1][0]} env steps from 1 trajectory, eval ratio {ratio[-1][1]:.3f} at the end "
      f"(return {ret[-1][1]:.1f}), best {ratio[best][1]:.3f} at step {ratio[best][0]} ({wall('irl')})")
PY
