#!/usr/bin/env bash
# The main job on a fresh machine: set up, then run the embedded demo.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
export PATH="$PWD/.venv/bin:$PATH"
exec target/debug/stirl run examples/sac/inverted_pendulum.toml --workers 2 "$@"
