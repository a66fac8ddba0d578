#!/usr/bin/env bash
# The GPU learner, measured in one prepared run: benchmark (a) at batch 100 and 256 and
# benchmark (d)'s ST-IRL iteration, stirl and Stable-Baselines3 on the same device in the
# same run, so each printed ratio compares like with like.
#
#   bash bench/gpu.sh [--device D] [--updates N] [--iterations I]
#
# Defaults: device cuda, 2000 timed updates per learner line, 2 IRL iterations (the
# ratio is taken over iterations 2.., bench/README.md (d)). `--device cpu` runs the same
# steps on the CPU, which is how the script is checked on a machine without a GPU.
#
# Needs, on the GPU machine (network for the first setup):
#   rm -rf .venv && STIRL_TORCH_FULL=1 scripts/setup.sh   # stirl against CUDA libtorch
#   bash bench/setup_venv.sh                              # SB3; its torch wheel has CUDA
# tch 0.26 does not expose CUDA graph capture, so the update runs eagerly on the GPU.
set -euo pipefail

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"

device=cuda
updates=2000
iterations=2
while [[ $# -gt 0 ]]; do
    case "$1" in
        --device) device="$2"; shift 2 ;;
        --updates) updates="$2"; shift 2 ;;
        --iterations) iterations="$2"; shift 2 ;;
        *) echo "usage: $0 [--device D] [--updates N] [--iterations I]" >&2; exit 2 ;;
    esac
done

echo "date: $(date -u '+%Y-%m-%d %H:%M UTC')"
if [[ "$device" != cpu ]]; then
    nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader ||
        { echo "gpu.sh: nvidia-smi found no GPU for --device $device" >&2; exit 1; }
fi

for batch in 100 256; do
    echo "== bench (a), batch $batch, device $device"
    bash bench/learner.sh --batch "$batch" --device "$device" --updates "$updates"
done
echo "== bench (d), one ST-IRL-WC iteration on Hopper-v5, device $device"
bash bench/irl_iteration.sh --iterations "$iterations" --device "$device"
