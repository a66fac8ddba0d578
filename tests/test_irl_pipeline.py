"""The IRL pipeline through the real server and a real worker on stirl/PointMaze-v0:
a SAC expert, a collect job writing a 1-trajectory dataset, then each IRL algorithm
for a smoke budget (2 iterations), which must finish with finite metrics and a
reward checkpoint. Also the IRL bad-input cases. Learning quality at a real budget
is not asserted here (see the README's "Status")."""

from __future__ import annotations

import json
import math

from conftest import EXAMPLES, cli, connected_workers, wait_final, wait_for

from stirl_worker.proto.stirl.v1 import jobs_pb2


def submit(server, path) -> str:
    out = cli(server, "submit", str(path))
    assert out.returncode == 0, out.stderr
    return out.stdout.strip()


def collect_dataset(server, tmp_path, expert_id: str) -> str:
    """Rolls the expert's best checkpoint out into a 1-trajectory dataset (the collect example); returns its id."""
    collect_spec = tmp_path / "collect.toml"
    collect_spec.write_text((EXAMPLES / "collect" / "point_maze.toml").read_text().replace("EXPERT_JOB_ID", expert_id))
    collected = wait_final(server, submit(server, collect_spec), 120)
    assert collected.state == jobs_pb2.JOB_STATE_SUCCEEDED, collected.reason
    return collected.reason.removeprefix("wrote dataset ")


def irl_smoke_spec(dataset_id: str) -> str:
    """The ST-IRL PointMaze example on `dataset_id` at a smoke budget (2 iterations, 20 critic steps)."""
    base = (EXAMPLES / "irl" / "point_maze_st_irl.toml").read_text().replace("DATASET_ID", dataset_id)
    return base.replace("iterations = 30", "iterations = 2").replace("disc_iters = 200", "disc_iters = 20")


def test_collect_then_every_irl_algorithm_runs(server, start_worker, tmp_path):
    start_worker("w0")
    wait_for(lambda: connected_workers(server) == 1, 60, "the worker to connect")

    expert_spec = tmp_path / "expert.toml"
    expert_spec.write_text((EXAMPLES / "sac" / "point_maze_expert.toml").read_text()
                           .replace("total_env_steps = 20000", "total_env_steps = 3000").replace("every_steps = 2000", "every_steps = 1500"))
    expert = wait_final(server, submit(server, expert_spec), 300)
    assert expert.state == jobs_pb2.JOB_STATE_SUCCEEDED, expert.reason

    dataset_id = collect_dataset(server, tmp_path, expert.id)
    listed = cli(server, "datasets", "show", dataset_id)
    assert listed.returncode == 0 and "1 x 100 steps (obs 4, act 2)" in listed.stdout, listed.stdout + listed.stderr
    import numpy as np

    data = np.load(server.data_dir / "datasets" / f"{dataset_id}.npz")
    assert data["obs"].shape == (1, 101, 4) and data["acts"].shape == (1, 100, 2) and data["lengths"].tolist() == [100]

    base = irl_smoke_spec(dataset_id)
    variants = {
        "st-irl": base,
        "st-irl-gp": base.replace('constraint = "weight-clip"', 'constraint = "gradient-penalty"').replace('optimizer = "rmsprop"', 'optimizer = "adam"'),
        "maxent-irl": base.replace('algorithm = "st-irl"', 'algorithm = "maxent-irl"').replace('constraint = "weight-clip"\n', ""),
        "f-irl": base.replace('algorithm = "st-irl"', 'algorithm = "f-irl"').replace('constraint = "weight-clip"', 'divergence = "js"').replace('optimizer = "rmsprop"', 'optimizer = "adam"'),
    }
    for name, text in variants.items():
        spec = tmp_path / f"{name}.toml"
        spec.write_text(text)
        job = wait_final(server, submit(server, spec), 300)
        assert job.state == jobs_pb2.JOB_STATE_SUCCEEDED, f"{name}: {job.reason}"
        run_dir = server.data_dir / "runs" / job.id
        rows = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]
        tags = {r["tag"] for r in rows}
        for tag in ["losses/reward", "eval/return", "eval/normalized_score", "eval/success_rate"]:
            assert tag in tags, f"{name}: {tag} missing"
        if name.startswith("st-irl"):
            assert "irl/wasserstein" in tags
        assert all(math.isfinite(r["value"]) for r in rows if r["tag"].startswith(("irl/", "losses/", "eval/"))), name
        best = (run_dir / "checkpoints" / "best.txt").read_text().strip()
        manifest = json.loads((run_dir / "checkpoints" / best / "manifest.json").read_text())
        assert manifest["reward"]["dataset"] == dataset_id and manifest["obs_dim"] == 4
        from safetensors.numpy import load_file

        reward = load_file(str(run_dir / "checkpoints" / best / "reward.safetensors"))
        assert reward["fc1.weight"].shape == (64, 4) and reward["fc3.weight"].shape == (1, 64)

    # Bad input: named field, nothing stored.
    before = len(server.jobs.ListJobs(jobs_pb2.ListJobsRequest()).jobs)
    for edit, message in [
        (("expert_trajs = 1", "expert_trajs = 5"), f"expert_trajs: 5 is more than the 1 trajectories in dataset `{dataset_id}`"),
        (('algorithm = "st-irl"', 'algorithm = "dqn-irl"'), "algorithm: unknown algorithm `dqn-irl`; expected one of: st-irl, maxent-irl, f-irl"),
        (("clip = 1.0", "clip = 0.0"), "critic.clip: must be a positive number, got 0"),
        ((f'dataset = "{dataset_id}"', 'dataset = "d-missing"'), "dataset: no dataset `d-missing`"),
    ]:
        spec = tmp_path / "bad.toml"
        spec.write_text(base.replace(*edit))
        out = cli(server, "submit", str(spec))
        assert out.returncode == 1 and message in out.stderr, out.stderr
    assert len(server.jobs.ListJobs(jobs_pb2.ListJobsRequest()).jobs) == before
    assert server.alive()
