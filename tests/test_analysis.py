"""The analysis commands through the real server and a real worker on
stirl/PointMaze-v0: `stirl sweep` (a 2-point grid of tiny SAC jobs, and bad values
that submit nothing), `stirl compare` on them (table and PNG), then a smoke IRL job
on a dataset collected from one of them and `stirl reward-report` on it. The
budgets are smoke budgets: the numbers are checked for shape, not quality."""

from __future__ import annotations

import math
import struct
import tomllib

from stirl.v1 import jobs_pb2

from conftest import cli, connected_workers, wait_final, wait_for
from specs import edit_spec
from test_irl_pipeline import collect_dataset, irl_smoke_spec, submit

PNG_SIZE = (1024, 640)
# A PointMaze SAC job small enough for a smoke test (the expert example's settings
# at a 1 500-step budget).
TINY_SAC = """
kind = "rl"
name = "tiny-maze"
env = "stirl/PointMaze-v0"
total_env_steps = 1500

[sac]
hidden = [64, 64]
lr = 0.001
learning_starts = 500

[learner]
threads = 1

[eval]
every_steps = 500
episodes = 2
"""


def tiny_irl_spec(dataset_id: str) -> str:
    """The smoke ST-IRL job at an even smaller budget (200 SAC steps per iteration, 2 eval episodes)."""
    return edit_spec(irl_smoke_spec(dataset_id), {"eval.episodes": 2}, add={"sac.learning_starts": 200, "irl.sac_steps_per_iter": 200})


def png_size(path) -> tuple[int, int]:
    try:
        from PIL import Image
    except ImportError:
        data = path.read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and data[12:16] == b"IHDR"
        return struct.unpack(">II", data[16:24])
    with Image.open(path) as im:
        im.load()  # decodes every pixel, not just the header
        return im.size


def job_count(server) -> int:
    return len(server.jobs.ListJobs(jobs_pb2.ListJobsRequest()).jobs)


def table_rows(stdout: str, ids) -> dict[str, list[str]]:
    return {line.split()[0]: line.split() for line in stdout.splitlines() if line.split() and line.split()[0] in ids}


def test_sweep_compare_and_reward_report(server, start_worker, tmp_path):
    start_worker("w0")
    wait_for(lambda: connected_workers(server) == 1, 60, "the worker to connect")

    spec = tmp_path / "tiny.toml"
    spec.write_text(TINY_SAC)

    # Bad values and unknown keys are named, and nothing is submitted.
    for args, message in [
        (["--set", "sac.lr=0.001,-1"], "--set sac.lr=-1: invalid job spec: sac.lr: must be a positive number, got -1"),
        (["--set", "sac.lrr=0.1"], "unknown field `lrr`"),
        (["--set", "sac.lr=0.001", "--set", "critic.clip=1"], "critic: only applies to irl jobs"),
    ]:
        out = cli(server, "sweep", str(spec), *args)
        assert out.returncode == 1 and message in out.stderr, out.stderr
        assert out.stdout == ""
    assert job_count(server) == 0

    out = cli(server, "sweep", str(spec), "--set", "sac.lr=0.001,0.002", "--watch", timeout=300)
    assert out.returncode == 0, out.stdout + out.stderr
    submitted = [line.split() for line in out.stdout.splitlines() if line.startswith("j-")]
    assert [(name, setting) for _, name, setting in submitted] == [("tiny-maze-lr=0.001", "sac.lr=0.001"), ("tiny-maze-lr=0.002", "sac.lr=0.002")]
    ids = [row[0] for row in submitted]
    for (job_id, name, _), lr in zip(submitted, [0.001, 0.002]):
        target = tmp_path / f"{job_id}.toml"
        got = cli(server, "download", job_id, "spec.toml", "--output", str(target))
        assert got.returncode == 0, got.stderr
        resolved = tomllib.loads(target.read_text())
        assert resolved["name"] == name and resolved["sac"]["lr"] == lr and resolved["total_env_steps"] == 1500
        assert wait_final(server, job_id, 10).state == jobs_pb2.JOB_STATE_SUCCEEDED

    # rl jobs log no expert ratio: compare falls back to eval/return and says so.
    png = tmp_path / "compare.png"
    out = cli(server, "compare", *ids, "--output", str(png))
    assert out.returncode == 0, out.stderr
    assert "eval/expert_ratio was logged by none of these jobs; showing eval/return" in out.stdout
    assert "FINAL eval/return" in out.stdout
    rows = table_rows(out.stdout, ids)
    assert set(rows) == set(ids)
    for job_id, name, _ in submitted:
        row = rows[job_id]
        assert row[1] == name and row[2] == "succeeded"
        assert math.isfinite(float(row[3])) and float(row[4]) >= float(row[3])  # best >= final
        assert row[5] == "-" and float(row[6]) >= 0  # no W_est for SAC; wall-clock seconds
    assert png_size(png) == PNG_SIZE

    # A smoke IRL job on a dataset from the first sweep job, then its reward report.
    dataset_id = collect_dataset(server, tmp_path, ids[0])
    npz = b"".join(c.data for c in server.jobs.DownloadDataset(jobs_pb2.DownloadDatasetRequest(id=dataset_id)))
    assert npz == (server.data_dir / "datasets" / f"{dataset_id}.npz").read_bytes()
    irl_spec = tmp_path / "irl.toml"
    irl_spec.write_text(tiny_irl_spec(dataset_id))
    irl = wait_final(server, submit(server, irl_spec), 300)
    assert irl.state == jobs_pb2.JOB_STATE_SUCCEEDED, irl.reason

    # PointMaze's returns are negative, so it logs no expert ratio: name the score to show.
    out = cli(server, "compare", irl.id, "--tag", "eval/normalized_score", "--output", str(tmp_path / "irl.png"))
    assert out.returncode == 0 and "FINAL eval/normalized_score" in out.stdout, out.stdout + out.stderr
    assert math.isfinite(float(table_rows(out.stdout, [irl.id])[irl.id][5])), out.stdout  # W_est

    report = tmp_path / "report.png"
    before = job_count(server)
    out = cli(server, "reward-report", irl.id, "--episodes", "2", "--output", str(report), timeout=180)
    assert out.returncode == 0, out.stdout + out.stderr
    best = (server.data_dir / "runs" / irl.id / "checkpoints" / "best.txt").read_text().strip()
    assert f"checkpoint {best} (st-irl" in out.stdout, out.stdout
    rows = {" ".join(line.split()[:2]): line.split()[2:] for line in out.stdout.splitlines() if line.startswith(("random policy", "final policy"))}
    assert set(rows) == {"random policy", "final policy"}, out.stdout
    assert job_count(server) == before + 2
    for label, (collect_job, dataset, n, pearson, spearman) in rows.items():
        assert int(n) == 2 * 100, out.stdout
        assert all(-1.0 <= float(v) <= 1.0 for v in (pearson, spearman)), out.stdout
        meta = server.jobs.GetDataset(jobs_pb2.GetDatasetRequest(id=dataset))
        want_random = label == "random policy"
        assert (meta.source == "uniformly random actions") if want_random else meta.source.startswith(f"job {irl.id} "), meta.source
    assert png_size(report) == PNG_SIZE

    # An rl job has no learned reward.
    out = cli(server, "reward-report", ids[0])
    assert out.returncode == 1 and "reward-report needs an irl job" in out.stderr, out.stderr
    assert server.alive()
