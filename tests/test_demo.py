"""`stirl demo` (the embedded PointMaze reward-transfer demo) at a smoke budget, as a
real process: exit 0, the table with one row per variant, the pictures and the JSON
report, the shipped dataset imported once. Then, into the same data folder, a run
interrupted with SIGINT (its jobs cancelled, a clean exit) and a fresh run that
works beside everything the earlier two left there."""

from __future__ import annotations

import json
import math
import os
import re
import signal
import subprocess
from pathlib import Path

from conftest import BIN, _venv_bin, cli
from test_analysis import png_size

VARIANTS = [f"stirl/PointMaze{v}-v0" for v in ("I", "II", "III", "IV", "V")]
MAZE_PNG = (1000, 840)
SMOKE = ("--irl-iterations", "2", "--transfer-steps", "1500", "--workers", "2")
PHASES = ["1/4 importing", "2/4 ST-IRL", "3/4 transfer", "4/4 drawing"]


def demo(data: Path, out: Path) -> subprocess.CompletedProcess:
    done = cli(None, "demo", *SMOKE, "--data-dir", str(data), "--output-dir", str(out), timeout=480)
    assert done.returncode == 0, done.stderr[-3000:]
    return done


def imported(data: Path) -> list[dict]:
    metas = (json.loads(p.read_text()) for p in (data / "datasets").glob("*.json"))
    return [m for m in metas if m["source"] == "imported from point_maze_expert.npz"]


def check_output(done: subprocess.CompletedProcess, out: Path) -> dict:
    """The table, the pictures after it, and the JSON report; returns the report."""
    positions = [done.stderr.find(p) for p in PHASES]
    assert -1 not in positions and positions == sorted(positions), done.stderr[-3000:]
    lines = done.stdout.splitlines()
    header = next(i for i, line in enumerate(lines) if line.split()[:4] == ["ENV", "TRANSFER", "TRUE-REWARD", "SAC"])
    assert lines[header].rstrip().endswith("RANDOM"), done.stdout
    assert [line.split()[0] for line in lines[header + 2 : header + 2 + len(VARIANTS)]] == VARIANTS, done.stdout
    pictures = [(i, m.group(1)) for i, line in enumerate(lines) if (m := re.match(r"picture\s+(\S+\.png)\b", line))]
    assert len(pictures) == 1 + len(VARIANTS), done.stdout
    assert all(i > header + 1 + len(VARIANTS) for i, _ in pictures), "the pictures come after the table"
    for _, path in pictures:
        assert Path(path).parent == out and png_size(Path(path)) == MAZE_PNG, path

    report = json.loads((out / "report.json").read_text())
    assert [r["env"] for r in report["rows"]] == VARIANTS
    for row in report["rows"]:
        for side in ("transfer", "true_reward", "random"):
            assert row[side]["state"] == "succeeded" and math.isfinite(row[side]["mean_return"]), row
        assert row["random"]["success_rate"] < 0.2, row
    assert report["all_succeeded"] is True
    assert sorted(p["output"] for p in report["pictures"]) == sorted(path for _, path in pictures)
    assert [p["heat"] is not None for p in report["pictures"]] == [True] + [False] * len(VARIANTS)
    return report


def test_demo_runs_imports_once_and_reruns_in_the_same_folder(tmp_path):
    data, out = tmp_path / "data", tmp_path / "out"
    first = check_output(demo(data, out), out)
    [dataset] = imported(data)
    assert (dataset["id"], dataset["episodes"], dataset["horizon"], dataset["obs_dim"], dataset["state_only"]) == (first["dataset"], 1, 100, 4, True)

    # SIGINT during the transfer phase, once its jobs are submitted (the last
    # variant's ids are printed), cancels them and shuts down cleanly.
    env = {**os.environ, "PATH": f"{_venv_bin()}:{os.environ['PATH']}"}
    proc = subprocess.Popen([str(BIN / "stirl"), "demo", *SMOKE, "--data-dir", str(data), "--output-dir", str(tmp_path / "out2")],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    seen = []
    for line in proc.stderr:
        seen.append(line)
        if line.startswith(f"{VARIANTS[-1]}: transfer j-"):
            proc.send_signal(signal.SIGINT)
            break
    stdout, rest = proc.communicate(timeout=120)
    stderr = "".join(seen) + rest
    assert proc.returncode == 1, stderr[-3000:]
    assert re.search(r"interrupted: cancelled j-", stderr), stderr[-3000:]
    assert "ENV" not in stdout and not (tmp_path / "out2" / "report.json").exists()

    # A fresh run beside the earlier runs' jobs and datasets: nothing of theirs was
    # left unfinished, and the report and pictures are replaced with the new run's.
    again = demo(data, out)
    assert "unfinished jobs of an earlier run" not in again.stderr
    second = check_output(again, out)
    assert second["irl_job"] != first["irl_job"] and {d["id"] for d in imported(data)} >= {first["dataset"], second["dataset"]}
