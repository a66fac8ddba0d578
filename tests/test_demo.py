"""`stirl demo` (the embedded PointMaze reward-transfer demo, `stirl study` with one
seed and no true-reward SAC) at a smoke budget, as a real process: exit 0, the table with one row and a
verdict per variant, the grid picture, the JSON report and the CSV, the shipped
dataset imported once. Then, into the same data folder, a run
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
GRID_PNG = (3 * 1000, 2 * 840)  # 2 rows of 3 maze panels: the source, then I to V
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
    header = next(i for i, line in enumerate(lines) if line.split()[:3] == ["VARIANT", "TRANSFER", "(learned"])
    assert lines[header].rstrip().endswith("TRANSFERRED?"), done.stdout
    rows = lines[header + 2 : header + 2 + len(VARIANTS)]
    assert [line.split()[0] for line in rows] == [v.removeprefix("stirl/") for v in VARIANTS], done.stdout
    assert all(re.search(r"(yes|NO) \(mean success (>=|<) 0\.8\)$", line) for line in rows), done.stdout
    assert re.match(r"the learned reward transferred \(mean success >= 0\.8\) in [0-5] of 5 variants, over 1 seed\(s\)$", lines[header + 2 + len(VARIANTS)]), done.stdout
    [(i, picture)] = [(i, m.group(1)) for i, line in enumerate(lines) if (m := re.match(r"picture\s+(\S+\.png)$", line))]
    assert i > header + 2 + len(VARIANTS), "the picture comes after the table"
    assert Path(picture) == out / "trajectories.png" and png_size(Path(picture)) == GRID_PNG, picture
    assert "TRUE-REWARD SAC was not run (`stirl demo --with-true-reward` or `stirl study` runs it)" in lines, done.stdout

    report = json.loads((out / "report.json").read_text())
    [rows] = report["per_seed"]
    assert [r["env"] for r in rows] == VARIANTS and [s["env"] for s in report["summary"]] == VARIANTS
    for row in rows:
        for side in ("transfer", "random"):
            assert row[side]["state"] == "succeeded" and math.isfinite(row[side]["mean_return"]), row
        assert row["true_reward"] is None, row
        assert row["random"]["success_rate"] < 0.2, row
    for s in report["summary"]:
        assert s["transfer"]["success"]["n"] == 1 and s["transferred"] == (s["transfer"]["success"]["mean"] >= 0.8), s
    assert report["all_succeeded"] is True and report["seeds"] == 1 and len(report["irl_jobs"]) == 1
    csv = (out / "summary.csv").read_text().splitlines()
    assert csv[0].startswith("env,learner,seeds,success_mean") and len(csv) == 1 + 3 * len(VARIANTS), csv
    return report


def test_demo_runs_imports_once_and_reruns_in_the_same_folder(tmp_path):
    data, out = tmp_path / "data", tmp_path / "out"
    first = check_output(demo(data, out), out)
    [dataset] = imported(data)
    assert (dataset["id"], dataset["episodes"], dataset["horizon"], dataset["obs_dim"], dataset["state_only"]) == (first["dataset"], 1, 100, 4, True)

    # SIGINT during the transfer phase, once its jobs are submitted (the last
    # variant's ids are printed), cancels them and shuts down cleanly.
    env = {**os.environ, "PATH": f"{_venv_bin()}:{os.environ['PATH']}"}
    proc = subprocess.Popen([str(BIN / "stirl"), "demo", *SMOKE, "--data-dir", str(data), "--output-dir", str(tmp_path / "out2")], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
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
    assert "VARIANT" not in stdout and not (tmp_path / "out2" / "report.json").exists()

    # A fresh run beside the earlier runs' jobs and datasets: nothing of theirs was
    # left unfinished, and the report and pictures are replaced with the new run's.
    again = demo(data, out)
    assert "unfinished jobs of an earlier run" not in again.stderr
    second = check_output(again, out)
    assert second["irl_jobs"] != first["irl_jobs"] and {d["id"] for d in imported(data)} >= {first["dataset"], second["dataset"]}


def test_bad_study_options_get_one_line_and_start_nothing(tmp_path):
    for args, message in [
        (("--seeds", "0"), "error: --seeds must be between 1 and 20, got 0"),
        (("--variants", "stirl/PointMazeVI-v0"), "error: --variants: unknown PointMaze variant `stirl/PointMazeVI-v0`; expected one of "),
    ]:
        data = tmp_path / "data"
        done = cli(None, "study", *args, "--data-dir", str(data), timeout=60)
        lines = done.stderr.strip().splitlines()
        assert done.returncode == 1 and len(lines) == 1 and lines[0].startswith(message), done.stderr
        assert not data.exists(), "a refused study started a server"
