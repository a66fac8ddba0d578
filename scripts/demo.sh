#!/usr/bin/env bash
# The main job on a fresh machine: set up, then run the embedded demo (`stirl demo`,
# the PointMaze reward transfer). Arguments go to `stirl demo`, e.g. --workers 4.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
export PATH="$PWD/.venv/bin:$PATH"
exec target/debug/stirl demo "$@"
