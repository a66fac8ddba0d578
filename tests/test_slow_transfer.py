"""The transfer study's acceptance, as a slow check: `stirl study` at its default
budget (5 seeds; per seed, ST-IRL on stirl/PointMaze-v0 from the shipped expert
trajectory, then SAC on the frozen reward and on the true reward in each of
stirl/PointMaze{I,II,III,IV,V}-v0 at the same budget and seed, and a random policy),
as a real process with 2 worker processes. Bars, on the means over seeds of each
job's final deterministic evaluation (docs/algorithms.md, "The transfer study"):
- the transfer policy's mean success >= 0.8 in at least 4 of the 5 variants;
- in every variant, at least the true-reward SAC's mean success minus 0.1;
- the random policy's mean success < 0.2 everywhere.
Every figure is printed before the bars are checked. Run it with
`scripts/test.sh --slow -k study`; docs/measurements.md has its last table."""

from __future__ import annotations

import json

import pytest

from conftest import study_report

TRANSFER_BAR = 0.8
VARIANTS_AT_BAR = 4
MARGIN = 0.1
RANDOM_BAR = 0.2


@pytest.mark.slow
def test_the_transfer_study_at_its_default_budget(tmp_path):
    summary = study_report(tmp_path, timeout=3 * 3600)["summary"]
    success = {s["env"]: {k: s[k]["success"]["mean"] for k in ("transfer", "true_reward", "random")} for s in summary}
    print(json.dumps(success))
    assert sum(s["transfer"] >= TRANSFER_BAR for s in success.values()) >= VARIANTS_AT_BAR, success
    for env, s in success.items():
        assert s["transfer"] >= s["true_reward"] - MARGIN, (env, s)
        assert s["random"] < RANDOM_BAR, (env, s)
