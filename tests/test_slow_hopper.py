"""Slow check (not in CI): SAC with the SB3 defaults on Hopper-v5 for 100k env steps
reaches a deterministic eval return >= 1500.  Run: scripts/test.sh --slow -k hopper"""

from __future__ import annotations

import json
import time

import pytest

from conftest import EXAMPLES, cli

THRESHOLD = 1500.0


@pytest.mark.slow
def test_sac_hopper_100k_reaches_1500(tmp_path):
    data = tmp_path / "data"
    started = time.time()
    done = cli(None, "run", str(EXAMPLES / "sac" / "hopper.toml"), "--workers", "1", "--data-dir", str(data), timeout=3 * 3600)
    wall = time.time() - started
    assert done.returncode == 0, done.stderr[-3000:]
    run_dir = next((data / "runs").iterdir())
    evals = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]
    evals = [(r["step"], r["value"]) for r in evals if r["tag"] == "eval/return"]
    best = max(v for _, v in evals)
    print(f"Hopper-v5 SAC 100k: eval returns {evals}; best {best:.1f}; wall-clock {wall:.0f} s")
    assert best >= THRESHOLD
