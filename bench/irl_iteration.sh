#!/usr/bin/env bash
# Benchmark (d): seconds per ST-IRL-WC iteration on Hopper-v5 at f-IRL's settings,
# split by phase, against Stable-Baselines3's SAC's seconds per 1 000 env steps.
#
#   bash bench/irl_iteration.sh [--iterations N] [--sb3-steps S] [--workers W] [--threads L] [--device D] [--keep]
#
# Runs `stirl run` (embedded server, W local workers) on a copy of
# examples/irl/hopper_st_irl.toml cut to N iterations (default 3) with
# learner.threads = L (default 1) and learner.device = D (default cpu; "cuda" needs a CUDA
# build, docs/operations.md "A GPU learner"), reads the job's time/* metric rows (bench/irl_times.py), then
# times SB3's SAC.learn at the same SAC settings over S steps after learning starts
# (bench/sb3_sac_steps.py, 1 torch thread, on the same device). The expert dataset is 1 trajectory of
# 1 000 Hopper-v5 states under uniform random actions (reset when the env
# terminates), imported with `stirl datasets import`: timing does not depend on
# the expert's quality. Needs the SB3 venv ($BENCH_VENV, default .bench-venv; bench/setup_venv.sh).
set -euo pipefail

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
# The SB3 venv: bench/setup_venv.sh makes it at $BENCH_VENV, default .bench-venv.
venv="${BENCH_VENV:-$root/.bench-venv}"

iterations=3
sb3_steps=3000
workers=2
threads=1
device=cpu
keep=0
while [[ $# -gt 0 ]]; do
    case "$1" in
        --iterations) iterations="$2"; shift 2 ;;
        --sb3-steps) sb3_steps="$2"; shift 2 ;;
        --workers) workers="$2"; shift 2 ;;
        --threads) threads="$2"; shift 2 ;;
        --device) device="$2"; shift 2 ;;
        --keep) keep=1; shift ;;
        *) echo "usage: $0 [--iterations N] [--sb3-steps S] [--workers W] [--threads L] [--device D] [--keep]" >&2; exit 2 ;;
    esac
done

# No tokens, TLS or other server from the caller's environment.
for v in $(compgen -e | grep '^STIRL_' || true); do unset "$v"; done
export PATH="$root/.venv/bin:$PATH"

bash bench/setup_venv.sh >&2
cargo build -q --workspace --bins >&2
stirl="$root/target/debug/stirl"

tmp="$(mktemp -d /tmp/stirl-bench-irl.XXXXXX)"
server_pid=""
worker_pid=""
stop_import_server() {
    for pid in $worker_pid $server_pid; do kill "$pid" 2>/dev/null || true; wait "$pid" 2>/dev/null || true; done
    worker_pid=""; server_pid=""
}
cleanup() {
    stop_import_server
    if [[ "$keep" == 1 ]]; then echo "kept $tmp" >&2; else rm -rf "$tmp"; fi
}
trap cleanup EXIT

echo "date: $(date -u '+%Y-%m-%d %H:%M UTC')"
echo "machine: nproc=$(nproc) cpu=\"$(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2- | sed 's/^ *//')\" loadavg=$(cut -d' ' -f1 /proc/loadavg)"

# The expert dataset: 1 × 1000 × 11 states of Hopper-v5 under uniform random actions.
"$root/.venv/bin/python" - "$tmp/expert.npy" <<'PY'
import sys
import gymnasium as gym
import numpy as np
env = gym.make("Hopper-v5")
env.action_space.seed(0)
obs, _ = env.reset(seed=0)
states = []
while len(states) < 1000:
    obs, _, terminated, truncated, _ = env.step(env.action_space.sample())
    states.append(obs)
    if terminated or truncated:
        obs, _ = env.reset()
np.save(sys.argv[1], np.asarray(states, dtype=np.float32)[None])
PY
"$stirl" server --listen 127.0.0.1:0 --metrics-listen 127.0.0.1:0 --data-dir "$tmp/data" --ready-file "$tmp/ready.json" >"$tmp/import-server.log" 2>&1 &
server_pid=$!
for _ in $(seq 100); do [[ -s "$tmp/ready.json" ]] && break; sleep 0.1; done
addr="$(sed -n 's/.*"grpc":"\([^"]*\)".*/\1/p' "$tmp/ready.json")"
# The server checks the states' width against the env, which takes a connected worker.
stirl-worker --server "$addr" --max-envs 1 --log-level warning >"$tmp/import-worker.log" 2>&1 &
worker_pid=$!
dataset=""
for _ in $(seq 60); do
    dataset="$(STIRL_SERVER="$addr" "$stirl" datasets import "$tmp/expert.npy" --env Hopper-v5 2>>"$tmp/import.log" | awk '{print $1}')" && break
    sleep 0.5
done
stop_import_server
[[ "$dataset" == d-* ]] || { cat "$tmp/import.log" >&2; echo "dataset import failed" >&2; exit 1; }
echo "expert: dataset $dataset, 1 trajectory of 1000 Hopper-v5 states under uniform random actions (stirl datasets import)"

sed -e "s/^dataset = .*/dataset = \"$dataset\"/" -e "s/^iterations = .*/iterations = $iterations/" \
    examples/irl/hopper_st_irl.toml >"$tmp/spec.toml"
printf '\n[learner]\nthreads = %s\ndevice = "%s"\n' "$threads" "$device" >>"$tmp/spec.toml"
echo "stirl: examples/irl/hopper_st_irl.toml with irl.iterations = $iterations, learner.threads = $threads, learner.device = $device, $workers workers, debug (optimized) build"
start=$(date +%s)
if ! "$stirl" run "$tmp/spec.toml" --workers "$workers" --data-dir "$tmp/data" >"$tmp/run.log" 2>&1; then
    tail -30 "$tmp/run.log" >&2
    echo "stirl run failed" >&2
    exit 1
fi
echo "stirl run: $(( $(date +%s) - start )) s wall in all (job start, $iterations iterations, final eval)"
metrics="$(ls "$tmp"/data/runs/*/metrics.jsonl | head -1)"

sb3_line="$("$venv/bin/python" bench/sb3_sac_steps.py --steps "$sb3_steps" --threads 1 --device "$device")"
sb3="$(sed -n 's/.*seconds_per_1000_steps=\([0-9.]*\).*/\1/p' <<<"$sb3_line")"
echo "$sb3_line"
python3 bench/irl_times.py "$metrics" "$sb3"
