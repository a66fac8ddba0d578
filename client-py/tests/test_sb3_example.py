"""The slow check of examples/python/sb3_on_learned_reward.py: Stable-Baselines3 SAC
trains on the smoke ST-IRL job's reward in stirl/PointMazeI-v0 for a short budget and
reports its success and true return. It needs stable-baselines3 (and so torch) in the
interpreter running the tests: `pip install './client-py[sb3]'` in a venv whose torch
imports (the project's .venv has the lean libtorch only; bench/setup_venv.sh makes one
that works). Without SB3 it is skipped."""

from __future__ import annotations

import importlib.util
import os
import re
import subprocess
import sys

import pytest

from conftest import ROOT

EXAMPLE = ROOT / "examples" / "python" / "sb3_on_learned_reward.py"


@pytest.mark.slow
@pytest.mark.skipif(
    importlib.util.find_spec("stable_baselines3") is None,
    reason="needs stable-baselines3 (pip install './client-py[sb3]', with a torch that imports)",
)
def test_sb3_trains_on_a_stirl_reward_in_a_pointmaze_variant(client, server, irl_job):
    best = client.read(irl_job, "checkpoints/best.txt").decode().strip()
    folder = server.data_dir / "runs" / irl_job.id / "checkpoints" / best
    out = subprocess.run(
        [sys.executable, str(EXAMPLE), str(folder), "--steps", "3000", "--episodes", "5"],
        capture_output=True,
        text=True,
        timeout=1200,
        env={**os.environ, "OMP_NUM_THREADS": "1"},  # one core for torch, beside the server
    )
    print(out.stdout)
    assert out.returncode == 0, out.stderr[-3000:]
    last = out.stdout.strip().splitlines()[-1]
    m = re.fullmatch(
        r"SB3 SAC on stirl/PointMazeI-v0, 3000 steps on the learned reward: "
        r"success (\d)/5, true return (-?\d+\.\d)",
        last,
    )
    assert m, last
    assert len(re.findall(r"^episode \d: true return", out.stdout, re.M)) == 5
