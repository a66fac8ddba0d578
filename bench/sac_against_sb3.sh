#!/usr/bin/env bash
# Checks that stirl's SAC update is Stable-Baselines3's: target/debug/sac_trace runs stirl's
# updates on one minibatch at Hopper-v5 shapes and records the weights and noise, then
# bench/sac_against_sb3.py replays them in SB3 2.9's own SAC.train and compares the weights.
#
#   bash bench/sac_against_sb3.sh [--updates N] [--batch B] [--seed S]
#
# Defaults: 5 updates, batch 256, seed 0. The last line is
# `sac_against_sb3 updates=… batch=… max_diff=… elements_off_by_more_than_1e-06=…/…`;
# exit status 1 when the two differ (bench/sac_against_sb3.py says what counts).
# Needs the SB3 venv ($BENCH_VENV, default .bench-venv; bench/setup_venv.sh, run here when missing).
set -euo pipefail

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
venv="${BENCH_VENV:-$root/.bench-venv}"

bash bench/setup_venv.sh >&2
cargo build -q -p stirl-bench >&2

dir="$(mktemp -d)"
trap 'rm -rf "$dir"' EXIT
./target/debug/sac_trace --out "$dir/trace.safetensors" "$@" >&2
cd bench
"$venv/bin/python" sac_against_sb3.py "$dir/trace.safetensors"
