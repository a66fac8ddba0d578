#!/usr/bin/env bash
# One setup path for the README, the tests and CI. Idempotent: re-running it only
# does what is missing.
#   - .venv: the lean CPU libtorch (torch wheel, no CUDA deps), the worker package,
#     the client package and the test tools;
#   - the Rust workspace (debug build, which the tests and the demo use).
# Set STIRL_TORCH_FULL=1 for a GPU build: torch is installed with its CUDA
# dependencies instead (see README, "GPU learner").
set -euo pipefail
cd "$(dirname "$0")/.."

TORCH_VERSION=2.13.0
VENV=.venv
PY=${PYTHON:-python3}

if [ ! -x "$VENV/bin/python" ]; then
  echo "setup: creating $VENV"
  "$PY" -m venv "$VENV"
fi
pip() { "$VENV/bin/python" -m pip --disable-pip-version-check -q "$@"; }

if ! "$VENV/bin/python" -c "import importlib.metadata as m; assert m.version('torch') == '$TORCH_VERSION'" 2>/dev/null; then
  if [ "${STIRL_TORCH_FULL:-0}" = 1 ]; then
    echo "setup: installing torch==$TORCH_VERSION with CUDA (large download)"
    pip install "torch==$TORCH_VERSION"
  else
    # libtorch_cpu needs only these two CUDA libraries to load (DESIGN.md).
    echo "setup: installing lean CPU libtorch (torch==$TORCH_VERSION, --no-deps)"
    echo "setup: pip may then warn that torch requires packages it lacks (setuptools, sympy, ...):"
    echo "       harmless, since only the libtorch libraries are used, never Python torch"
    pip install --no-deps "torch==$TORCH_VERSION" nvidia-cuda-cupti==13.0.85 nvidia-cuda-runtime==13.0.96
  fi
fi

if ! "$VENV/bin/python" -c "import stirl_worker, pytest, tensorboard, grpc_reflection" 2>/dev/null; then
  echo "setup: installing the worker package and test tools"
  pip install -e "./worker-py[dev]" "tensorboard>=2.18"
fi

# The Python client is its own distribution (client-py/README.md says why); [dev] adds
# its optional tqdm, pandas and gymnasium, minari and datasets (stirl.formats), and its
# test tools. Never its [sb3] extra, which pulls torch.
if ! "$VENV/bin/python" -c "import stirl, stirl.wrappers, tqdm, pandas, minari, h5py, datasets, jsonpickle" 2>/dev/null; then
  echo "setup: installing the client package"
  pip install -e "./client-py[dev]"
fi

if [ -x target/debug/stirl ]; then
  echo "setup: building the Rust workspace (incremental)"
else
  echo "setup: building the Rust workspace: about 10 minutes on 2 cores the first time, silent until done"
fi
cargo build --workspace --bins --quiet
echo "setup: done"
