#!/usr/bin/env bash
# Runs every test: Rust unit tests, the worker's and the client's pytest suites, and
# the cross-process end-to-end tests (real server, real workers, real MuJoCo).
# Slow checks are excluded; run them with `scripts/test.sh --slow`.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
export PATH="$PWD/.venv/bin:$PATH"
deploy/validate.sh  # compose, k8s and Dockerfile checks; also installs PyYAML for tests/test_deploy.py

marker="not slow"
if [ "${1:-}" = "--slow" ]; then marker="slow"; shift; fi

echo "== lint (cargo fmt, cargo clippy, ruff)"
cargo fmt --all --check
cargo clippy --workspace --all-targets --quiet -- -D warnings
for pkg in worker-py client-py; do (cd "$pkg" && ruff check --quiet . && ruff format --check --quiet .); done
ruff check --quiet tests bench && ruff format --check --quiet tests bench
echo "== cargo test"
cargo test --workspace --quiet
echo "== worker-py (pytest)"
(cd worker-py && python -m pytest -q)
echo "== client-py (pytest, -m '$marker')"
(cd client-py && python -m pytest -q -m "$marker")
echo "== end-to-end (pytest tests/, -m '$marker')"
# --durations: the slowest tests, so a run that grows towards CI's limit shows why.
python -m pytest -q tests -m "$marker" --durations=15 "$@"
