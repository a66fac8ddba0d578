"""Slow check (not in CI, since it needs the SB3 venv): stirl's SAC update is Stable-Baselines3's.

target/debug/sac_trace runs 20 of stirl's updates on one minibatch at Hopper-v5 shapes and
records the weights and the noise; bench/sac_against_sb3.py replays them in SB3 2.9's own
`SAC.train` from the same weights and compares the weights after the last update. A few seconds.
Needs the SB3 venv (bash bench/setup_venv.sh; $BENCH_VENV, default .bench-venv).
Run: scripts/test.sh --slow -k sb3_update"""

from __future__ import annotations

import re
import subprocess

import pytest

from conftest import BIN, ROOT, bench_python


@pytest.mark.slow
@pytest.mark.parametrize("batch", [100, 256])
def test_sac_update_matches_sb3_update_on_the_same_inputs(tmp_path, batch):
    trace = tmp_path / "trace.safetensors"
    subprocess.run(
        [str(BIN / "sac_trace"), "--out", str(trace), "--updates", "20", "--batch", str(batch), "--seed", "3"],
        check=True,
        capture_output=True,
        timeout=120,
    )
    replay = subprocess.run(
        [str(bench_python()), "sac_against_sb3.py", str(trace)],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=ROOT / "bench",
    )
    summary = replay.stdout.strip().splitlines()[-1]
    print(summary)
    assert replay.returncode == 0, replay.stdout[-3000:] + replay.stderr[-3000:]
    off, total = map(int, re.search(r"=(\d+)/(\d+)$", summary).groups())
    assert total == 349_963  # every variable of the actor, both critics, both targets and log α
    assert off <= total // 1000
