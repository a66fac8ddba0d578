"""The IRL pipeline through the real server and a real worker on stirl/PointMaze-v0:
a SAC expert, a collect job writing a 1-trajectory dataset, then each IRL algorithm
for a smoke budget (2 iterations, or 2 500 env steps for the replay-based ones), which
must finish with finite metrics and a reward checkpoint (AIRL's, its g, drives a transfer
job on PointMazeI); then a transfer job on PointMazeIV with the ST-IRL reward, the
random-policy reference, and the refusals of rewards that do not fit. Also the IRL
bad-input cases. Learning quality at a real budget is asserted elsewhere: ST-IRL's
in CI by tests/test_crash_recovery.py, the transfer's by the slow checks
tests/test_transfer_chain.py and tests/test_slow_transfer.py."""

from __future__ import annotations

import json
import math

import numpy as np
from safetensors.numpy import load_file
from stirl.v1 import jobs_pb2

from conftest import EXAMPLES, cli, connected_workers, wait_final, wait_for
from specs import edit_spec


def submit(server, path) -> str:
    out = cli(server, "submit", str(path))
    assert out.returncode == 0, out.stderr
    return out.stdout.strip()


def smoke_expert(server, tmp_path) -> jobs_pb2.Job:
    """The PointMaze expert example at a smoke budget (3 000 steps), finished."""
    expert_spec = tmp_path / "expert.toml"
    expert_spec.write_text(edit_spec(EXAMPLES / "sac" / "point_maze_expert.toml", {"total_env_steps": 3000, "eval.every_steps": 1500}))
    expert = wait_final(server, submit(server, expert_spec), 300)
    assert expert.state == jobs_pb2.JOB_STATE_SUCCEEDED, expert.reason
    return expert


def collect_dataset(server, tmp_path, expert_id: str) -> str:
    """Rolls the expert's best checkpoint out into a 1-trajectory dataset (the collect example); returns its id."""
    collect_spec = tmp_path / "collect.toml"
    collect_spec.write_text(edit_spec(EXAMPLES / "collect" / "point_maze.toml", {"collect.job": expert_id}))
    collected = wait_final(server, submit(server, collect_spec), 120)
    assert collected.state == jobs_pb2.JOB_STATE_SUCCEEDED, collected.reason
    # Progress counts the episodes' env steps (1 x 100), not the spec's nominal RL budget.
    assert (collected.progress.env_steps, collected.progress.total_env_steps) == (100, 100), collected.progress
    return collected.reason.removeprefix("wrote dataset ")


BACKGROUND_KEYS = ["reward.background_low", "reward.background_high", "reward.background_weight", "reward.background_slope", "reward.gradient_penalty"]


def irl_smoke_spec(dataset_id: str) -> str:
    """The ST-IRL PointMaze example on `dataset_id` at a smoke budget (2 iterations, 20 critic steps)."""
    return edit_spec(EXAMPLES / "irl" / "point_maze_st_irl.toml", {"dataset": dataset_id, "irl.iterations": 2, "irl.disc_iters": 20})


def test_collect_then_every_irl_algorithm_runs(server, start_worker, tmp_path):
    start_worker("w0")
    wait_for(lambda: connected_workers(server) == 1, 60, "the worker to connect")

    expert = smoke_expert(server, tmp_path)
    dataset_id = collect_dataset(server, tmp_path, expert.id)
    listed = cli(server, "datasets", "show", dataset_id)
    assert listed.returncode == 0 and "1 x 100 steps (obs 4, act 2)" in listed.stdout, listed.stdout + listed.stderr
    data = np.load(server.data_dir / "datasets" / f"{dataset_id}.npz")
    assert data["obs"].shape == (1, 101, 4) and data["acts"].shape == (1, 100, 2) and data["lengths"].tolist() == [100]

    base = irl_smoke_spec(dataset_id)
    variants = {
        "st-irl": base,
        "st-irl-gp": edit_spec(base, {"irl.constraint": "gradient-penalty", "critic.optimizer": "adam"}),
        # MaxEnt IRL has no covariance loss, so no background states to cap or hold to a slope.
        "maxent-irl": edit_spec(base, {"algorithm": "maxent-irl"}, remove=["irl.constraint", *BACKGROUND_KEYS]),
        "f-irl": edit_spec(base, {"algorithm": "f-irl", "critic.optimizer": "adam"}, add={"irl.divergence": "js"}, remove=["irl.constraint"]),
    }
    irl_jobs = {}
    for name, text in variants.items():
        spec = tmp_path / f"{name}.toml"
        spec.write_text(text)
        job = wait_final(server, submit(server, spec), 300)
        irl_jobs[name] = job.id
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
        # The example normalises observations: the statistics are the expert trajectory's.
        norm = manifest["reward"]["obs_norm"]
        assert np.allclose(norm["mean"], data["obs"][0, 1:].mean(0), atol=1e-5) and np.allclose(norm["std"], data["obs"][0, 1:].std(0), atol=1e-5), norm
        reward = load_file(str(run_dir / "checkpoints" / best / "reward.safetensors"))
        # The example's reward reads the position only (reward.inputs = [0, 1]).
        assert reward["fc1.weight"].shape == (64, 2) and reward["fc3.weight"].shape == (1, 64)

    # The replay-based baselines (§5), from their examples at a smoke budget.
    adversarial_jobs = {}
    for algorithm in ("gail", "f_max_rkl", "airl"):
        spec = tmp_path / f"{algorithm}.toml"
        spec.write_text(edit_spec(EXAMPLES / "irl" / f"point_maze_{algorithm}.toml", {"dataset": dataset_id, "total_env_steps": 2500, "eval.every_steps": 1000}, add={"sac.learning_starts": 1000}))
        job = wait_final(server, submit(server, spec), 300)
        assert job.state == jobs_pb2.JOB_STATE_SUCCEEDED, f"{algorithm}: {job.reason}"
        assert job.progress.env_steps == 2500
        run_dir = server.data_dir / "runs" / job.id
        rows = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]
        disc = [r["value"] for r in rows if r["tag"] == "losses/discriminator"]
        assert disc and all(math.isfinite(v) for v in disc), algorithm
        assert {"eval/return", "eval/normalized_score", "eval/success_rate"} <= {r["tag"] for r in rows}
        best = (run_dir / "checkpoints" / "best.txt").read_text().strip()
        assert (run_dir / "checkpoints" / best / "disc.safetensors").exists()
        adversarial_jobs[algorithm] = job.id
        # Only AIRL's discriminator holds a reward of §6: its g, with the statistics it read.
        manifest = json.loads((run_dir / "checkpoints" / best / "manifest.json").read_text())
        assert (manifest["reward"] is not None) == (algorithm == "airl"), (algorithm, manifest["reward"])
        if algorithm == "airl":
            assert manifest["reward"]["algorithm"] == "airl" and manifest["reward"]["bound"] == "clamp"
            assert np.allclose(manifest["reward"]["obs_norm"]["mean"], data["obs"][0, 1:].mean(0), atol=1e-5)
            assert load_file(str(run_dir / "checkpoints" / best / "reward.safetensors"))["fc1.weight"].shape == (64, 4)

    # AIRL's g, frozen, drives a transfer job in a moved-wall variant.
    text = edit_spec(EXAMPLES / "transfer" / "point_maze_iv.toml", {"reward.checkpoint": adversarial_jobs["airl"], "env": "stirl/PointMazeI-v0", "total_env_steps": 1500})
    airl_transfer = tmp_path / "airl-transfer.toml"
    airl_transfer.write_text(text)
    job = wait_final(server, submit(server, airl_transfer), 300)
    assert job.state == jobs_pb2.JOB_STATE_SUCCEEDED and job.progress.env_steps == 1500, job.reason

    check_transfer(server, tmp_path, irl_jobs["st-irl"], expert.id)

    # Bad input: named field, nothing stored. (edit_spec refuses a key the example no longer has.)
    before = len(server.jobs.ListJobs(jobs_pb2.ListJobsRequest()).jobs)
    for edit, message in [
        ({"expert_trajs": 5}, f"expert_trajs: 5 is more than the 1 trajectories in dataset `{dataset_id}`"),
        ({"algorithm": "dqn-irl"}, "algorithm: unknown algorithm `dqn-irl`; expected one of: st-irl, maxent-irl, f-irl, f-max-rkl, gail, airl"),
        ({"critic.clip": 0.0}, "critic.clip: must be a positive number, got 0"),
        ({"dataset": "d-missing"}, "dataset: no dataset `d-missing`"),
    ]:
        spec = tmp_path / "bad.toml"
        spec.write_text(edit_spec(base, edit))
        out = cli(server, "submit", str(spec))
        assert out.returncode == 1 and message in out.stderr, out.stderr
    assert len(server.jobs.ListJobs(jobs_pb2.ListJobsRequest()).jobs) == before
    assert server.alive()


def check_transfer(server, tmp_path, reward_job: str, expert_job: str) -> None:
    """`stirl transfer` at a smoke budget (the transfer job, SAC on the true reward and
    the random reference, on the transfer example), then the refusals."""
    report = tmp_path / "transfer.json"
    out = cli(server, "transfer", reward_job, "--envs", "stirl/PointMazeIV-v0,stirl/PointMazeI-v0", "--steps", "2000", "--json", str(report), timeout=600)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    assert lines[0].split() == ["ENV", "TRANSFER", "TRUE-REWARD", "SAC", "RANDOM"], out.stdout
    assert [line.split()[0] for line in lines[2:]] == ["stirl/PointMazeIV-v0", "stirl/PointMazeI-v0"], out.stdout
    rows = json.loads(report.read_text())
    for row in rows:
        for side in ("transfer", "true_reward", "random"):
            assert row[side]["state"] == "succeeded", row
            assert math.isfinite(row[side]["mean_return"]) and 0.0 <= row[side]["success_rate"] <= 1.0, row
        assert row["random"]["success_rate"] < 0.2, row
    transfer_job = rows[0]["transfer"]["job"]
    spec = (server.data_dir / "runs" / transfer_job / "spec.toml").read_text()
    assert f'checkpoint = "{reward_job}"' in spec and 'env = "stirl/PointMazeIV-v0"' in spec and "total_env_steps = 2000" in spec
    assert "checkpoint" not in (server.data_dir / "runs" / rows[0]["true_reward"]["job"] / "spec.toml").read_text()

    random = wait_final(server, submit(server, EXAMPLES / "collect" / "point_maze_random.toml"), 120)
    assert random.state == jobs_pb2.JOB_STATE_SUCCEEDED, random.reason
    dataset = server.jobs.GetDataset(jobs_pb2.GetDatasetRequest(id=random.reason.removeprefix("wrote dataset ")))
    assert dataset.env == "stirl/PointMazeIV-v0" and dataset.episodes == 10 and dataset.source == "uniformly random actions"
    assert dataset.HasField("success_rate") and 0.0 <= dataset.success_rate < 0.2, dataset

    # The transfer example's placeholder, filled in; then five refusals.
    text = edit_spec(EXAMPLES / "transfer" / "point_maze_iv.toml", {"reward.checkpoint": reward_job})
    before = len(server.jobs.ListJobs(jobs_pb2.ListJobsRequest()).jobs)
    for env, reference, message in [
        ("Hopper-v5", reward_job, f"reward.checkpoint: `{reward_job}` scores 4-wide observations (learned on `stirl/PointMaze-v0`), but `Hopper-v5` observes 11"),
        ("InvertedPendulum-v5", reward_job, f"`{reward_job}` was learned on `stirl/PointMaze-v0` (PointMaze family); it does not apply to `InvertedPendulum-v5` (InvertedPendulum family)"),
        ("stirl/PointMazeIV-v0", expert_job, "only irl jobs write learned rewards"),
        ("stirl/PointMazeIV-v0", "j-missing", "reward.checkpoint: no job `j-missing`"),
        ("stirl/PointMazeIV-v0", f"{reward_job}/step-0000000001", "has no checkpoint `step-0000000001` with reward.safetensors"),
    ]:
        bad = tmp_path / "bad-transfer.toml"
        bad.write_text(edit_spec(text, {"env": env, "reward.checkpoint": reference}))
        out = cli(server, "submit", str(bad))
        assert out.returncode == 1 and message in out.stderr, (message, out.stderr)
    assert len(server.jobs.ListJobs(jobs_pb2.ListJobsRequest()).jobs) == before, "a refused transfer left a job behind"
    # `stirl transfer` into a list with one env of another family refuses it all
    # in one line before submitting anything, including the PointMaze target listed first.
    out = cli(server, "transfer", reward_job, "--envs", "stirl/PointMazeII-v0,InvertedPendulum-v5", "--steps", "2000")
    lines = out.stderr.strip().splitlines()
    assert out.returncode == 1 and len(lines) == 1, out.stderr
    assert lines[0] == (
        f"error: the reward `{reward_job}` was learned on stirl/PointMaze-v0 (PointMaze family) and does not apply to InvertedPendulum-v5 (InvertedPendulum family); nothing was submitted"
    ), out.stderr
    assert len(server.jobs.ListJobs(jobs_pb2.ListJobsRequest()).jobs) == before, "a refused transfer left a job behind"
