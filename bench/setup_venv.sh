#!/usr/bin/env bash
# Creates .bench-venv at the repository root with Stable-Baselines3 2.9 and
# gymnasium[mujoco], for the comparisons in bench/learner.sh and bench/irl_iteration.sh.
#
# torch is installed the lean CPU way: the torch wheel with --no-deps plus the two
# small CUDA runtime wheels libtorch_cpu links against. That is enough for the Rust
# side (tch loads libtorch_cpu), but Python's `import torch` also loads
# libtorch_cuda.so, whose NEEDED list names cuBLAS, cuDNN, cuFFT, cuSPARSE(Lt),
# cuRAND, cuFile, NVRTC, NCCL and NVSHMEM: those wheels are installed too (about
# 2.5 GB, only into .bench-venv; nothing runs on a GPU). Left out: triton,
# cuda-bindings, cuSOLVER and NVTX, which importing torch on the CPU does not need.
# SB3 goes in with --no-deps so that pip does not pull the rest; its real
# dependencies are listed here by hand.
#
# SB3 never goes into .venv (the project's own venv): only into .bench-venv.
# Idempotent: a venv that already imports everything is left alone.
set -euo pipefail

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
venv="${BENCH_VENV:-$root/.bench-venv}"
py="${PYTHON:-python3.11}"
command -v "$py" >/dev/null || py=python3

check() {
    "$venv/bin/python" - <<'EOF' 2>/dev/null
import torch, gymnasium, mujoco, safetensors, stable_baselines3
assert stable_baselines3.__version__.startswith("2.9"), stable_baselines3.__version__
gymnasium.make("Hopper-v5").close()
EOF
}

if [[ -x "$venv/bin/python" ]] && check; then
    echo "setup_venv: $venv already set up"
    exit 0
fi

[[ -x "$venv/bin/python" ]] || "$py" -m venv "$venv"
pip=("$venv/bin/python" -m pip install --disable-pip-version-check -q)

# torch (lean CPU recipe) and what it needs to import.
"${pip[@]}" --no-deps "torch==2.13.0" "nvidia-cuda-cupti==13.0.85" "nvidia-cuda-runtime==13.0.96"
"${pip[@]}" typing-extensions sympy networkx jinja2 filelock fsspec
"${pip[@]}" "cuda-toolkit[cublas,cufft,cufile,curand,cusparse,nvjitlink,nvrtc]==13.0.3" \
    "nvidia-cudnn-cu13==9.20.0.48" "nvidia-cusparselt-cu13==0.8.1" \
    "nvidia-nccl-cu13==2.29.7" "nvidia-nvshmem-cu13==3.4.5"

# Stable-Baselines3 without its torch requirement, then its own dependencies.
"${pip[@]}" --no-deps "stable-baselines3==2.9.*"
"${pip[@]}" "gymnasium[mujoco]" numpy cloudpickle pandas matplotlib
# For bench/sac_against_sb3.py, which reads stirl's trace.
"${pip[@]}" safetensors

if ! check; then
    echo "setup_venv: $venv does not import torch/gymnasium/mujoco/safetensors/stable_baselines3 2.9" >&2
    exit 1
fi
echo "setup_venv: $venv ready"
