"""Slow check (not in CI): stirl's SAC against Stable-Baselines3's on Hopper-v5, paired.

For each of seeds 0, 1 and 2, stirl runs examples/sac/hopper.toml (the SB3 / rl-zoo defaults,
100k env steps, 1 worker, 1 learner thread) while bench/sb3_hopper_100k.py trains SB3's SAC at
the same settings and evaluation schedule beside it: two runs at a time, so both see the same
load. stirl's mean best eval return over the three seeds must be at least 0.9 × SB3's.
1 to 2 h on 2 cores. Needs the SB3 venv (bash bench/setup_venv.sh; $BENCH_VENV, default
.bench-venv). Run: scripts/test.sh --slow -k hopper"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

from conftest import BIN, EXAMPLES, ROOT, bench_python, cli_env, read_jsonl
from specs import edit_spec

SEEDS = (0, 1, 2)
RATIO = 0.9
TIMEOUT_S = 2 * 3600


def _pair(tmp_path: Path, seed: int, python: Path) -> tuple[float, float]:
    """Best eval returns of stirl and SB3 for one seed, trained side by side."""
    spec = tmp_path / f"hopper-{seed}.toml"
    spec.write_text(edit_spec(EXAMPLES / "sac" / "hopper.toml", {"seed": seed}))
    data = tmp_path / f"data-{seed}"
    stirl = subprocess.Popen(
        [str(BIN / "stirl"), "run", str(spec), "--workers", "1", "--data-dir", str(data)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        env=cli_env(),
    )
    sb3 = subprocess.run(
        [str(python), str(ROOT / "bench" / "sb3_hopper_100k.py"), "--seed", str(seed)],
        capture_output=True,
        text=True,
        timeout=TIMEOUT_S,
        cwd=ROOT / "bench",
    )
    _, stirl_err = stirl.communicate(timeout=TIMEOUT_S)
    assert stirl.returncode == 0, stirl_err[-3000:]
    assert sb3.returncode == 0, sb3.stderr[-3000:]
    run_dir = next((data / "runs").iterdir())
    stirl_evals = [r["value"] for r in read_jsonl(run_dir / "metrics.jsonl") if r["tag"] == "eval/return"]
    sb3_best = float(re.search(r"best=([-0-9.]+)", sb3.stdout).group(1))
    print(f"seed {seed}: stirl evals {[round(v) for v in stirl_evals]}; {sb3.stdout.strip().splitlines()[-1]}")
    return max(stirl_evals), sb3_best


@pytest.mark.slow
def test_sac_hopper_100k_is_within_a_tenth_of_sb3_on_the_same_seeds(tmp_path):
    python = bench_python()
    pairs = [_pair(tmp_path, seed, python) for seed in SEEDS]
    stirl_mean = sum(s for s, _ in pairs) / len(pairs)
    sb3_mean = sum(b for _, b in pairs) / len(pairs)
    print(
        f"Hopper-v5 SAC 100k, seeds {SEEDS}: stirl best {[round(s) for s, _ in pairs]} (mean {stirl_mean:.1f}), "
        f"SB3 best {[round(b) for _, b in pairs]} (mean {sb3_mean:.1f}), ratio {stirl_mean / sb3_mean:.2f}"
    )
    assert stirl_mean >= RATIO * sb3_mean
