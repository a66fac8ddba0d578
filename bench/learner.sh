#!/usr/bin/env bash
# Benchmark (a): stirl's SAC learner updates/s against Stable-Baselines3 2.9, at
# Hopper-v5 shapes, on the CPU, with the same update count and thread count.
#
#   bash bench/learner.sh [--updates N] [--threads T] [--warmup W] [--batch B] [--device D]
#
# Defaults: 2000 updates, 50 warm-up, threads = nproc (libtorch's default here),
# batch 256 (SB3's default; IRL jobs use f-IRL's 100), device cpu (`--device cuda` runs
# both sides on the GPU and needs a CUDA build of torch in .venv and $BENCH_VENV).
# Needs the SB3 venv ($BENCH_VENV, default .bench-venv; bench/setup_venv.sh, run here when missing).
set -euo pipefail

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
# The SB3 venv: bench/setup_venv.sh makes it at $BENCH_VENV, default .bench-venv.
venv="${BENCH_VENV:-$root/.bench-venv}"

updates=2000
warmup=50
batch=256
device=cpu
threads="$(nproc)"
while [[ $# -gt 0 ]]; do
    case "$1" in
        --updates) updates="$2"; shift 2 ;;
        --threads) threads="$2"; shift 2 ;;
        --warmup) warmup="$2"; shift 2 ;;
        --batch) batch="$2"; shift 2 ;;
        --device) device="$2"; shift 2 ;;
        *) echo "usage: $0 [--updates N] [--threads T] [--warmup W] [--batch B] [--device D]" >&2; exit 2 ;;
    esac
done

bash bench/setup_venv.sh >&2
# The dev profile (optimized, bench/README.md "Release against the debug build"):
# a release build is no faster here and takes about 20 more minutes to make.
cargo build -q -p stirl-bench >&2

echo "machine: nproc=$(nproc) cpu=\"$(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2- | sed 's/^ *//')\" loadavg=$(cut -d' ' -f1 /proc/loadavg)"
# With every core busy, OpenMP's spinning barriers make other load ruinous
# (10x slower runs): benchmark on an otherwise idle machine, and look at loadavg.

stirl_line="$(./target/debug/sac_updates --updates "$updates" --warmup "$warmup" --threads "$threads" --batch "$batch" --device "$device")"
echo "$stirl_line"
sb3_line="$("$venv/bin/python" bench/sb3_sac_updates.py --updates "$updates" --warmup "$warmup" --threads "$threads" --batch "$batch" --device "$device")"
echo "$sb3_line"

rate() { sed -n 's/.*updates_per_s=\([0-9.]*\).*/\1/p' <<<"$1"; }
awk -v s="$(rate "$stirl_line")" -v b="$(rate "$sb3_line")" 'BEGIN { printf "ratio stirl/sb3 = %.2f\n", s / b }'
