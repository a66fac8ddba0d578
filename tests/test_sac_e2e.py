"""End to end: SAC learns InvertedPendulum-v5 through the real server and 2 real
workers, with metrics in JSONL, TensorBoard and Prometheus; and survives a worker
being SIGKILLed."""

from __future__ import annotations

import json

from stirl.v1 import jobs_pb2

from conftest import EXAMPLES, cli, connected_workers, get_job, metric_value, read_jsonl, wait_final, wait_for
from specs import edit_spec

SPEC = EXAMPLES / "sac" / "inverted_pendulum.toml"
# The example's budget; the acceptance bar is a deterministic eval return >= 900 (max 1000).
BUDGET_STEPS = 30_000
THRESHOLD = 900.0


def test_sac_learns_inverted_pendulum_with_two_workers(server, start_worker):
    start_worker("w0")
    start_worker("w1")
    wait_for(lambda: connected_workers(server) == 2, 60, "2 workers to connect")

    submitted = cli(server, "submit", str(SPEC))
    assert submitted.returncode == 0, submitted.stderr
    job_id = submitted.stdout.strip()

    # While it runs, /metrics shows the workers and the learner's update rate.
    def learning():
        text = server.metrics()
        ups = metric_value(text, f'stirl_updates_per_second{{job="{job_id}"}}')
        return ups is not None and ups > 0 and text

    text = wait_for(learning, 120, "a positive updates/s on /metrics")
    assert metric_value(text, "stirl_workers_connected") == 2

    job = wait_final(server, job_id, 900)
    assert job.state == jobs_pb2.JOB_STATE_SUCCEEDED, job.reason
    assert job.progress.env_steps >= BUDGET_STEPS

    run_dir = server.data_dir / "runs" / job_id
    rows = read_jsonl(run_dir / "metrics.jsonl")
    evals = [(r["step"], r["value"]) for r in rows if r["tag"] == "eval/return"]
    assert evals, "no eval/return logged"
    best_in_budget = max(v for s, v in evals if s <= BUDGET_STEPS + 1_000)
    print(f"eval/return by env step (seed 1): {evals}")
    assert best_in_budget >= THRESHOLD, f"best eval return {best_in_budget:.1f} < {THRESHOLD} within {BUDGET_STEPS} steps"
    for tag in ["losses/qf", "losses/actor", "losses/alpha", "charts/episodic_return", "perf/updates_per_s", "workers/policy_lag"]:
        assert any(r["tag"] == tag for r in rows), f"{tag} missing from metrics.jsonl"

    # The same run, read back with TensorBoard's own reader.
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(run_dir), size_guidance={"scalars": 0})
    acc.Reload()
    tb = [(e.step, e.value) for e in acc.Scalars("eval/return")]
    assert [s for s, _ in tb] == [s for s, _ in evals]
    assert all(abs(a - b) < 1e-3 * max(1.0, abs(b)) for (_, a), (_, b) in zip(tb, evals))
    assert "losses/qf" in acc.Tags()["scalars"]

    # Checkpoints: the policy loads as a plain state_dict, the manifest names it.
    best = (run_dir / "checkpoints" / "best.txt").read_text().strip()
    manifest = json.loads((run_dir / "checkpoints" / best / "manifest.json").read_text())
    assert manifest["env"] == "InvertedPendulum-v5" and manifest["obs_dim"] == 4 and manifest["act_dim"] == 1
    from safetensors.numpy import load_file

    policy = load_file(str(run_dir / "checkpoints" / best / "policy.safetensors"))
    assert policy["fc1.weight"].shape == (64, 4) and policy["mu.weight"].shape == (1, 64)

    listed = cli(server, "artifacts", job_id)
    assert listed.returncode == 0 and f"checkpoints/{best}/policy.safetensors" in listed.stdout


def test_a_killed_worker_loses_its_lease_and_a_restarted_one_rejoins(server, start_worker, tmp_path):
    spec = tmp_path / "short.toml"
    spec.write_text(edit_spec(SPEC, {"total_env_steps": 8000}))
    w0 = start_worker("w0")
    start_worker("w1")
    wait_for(lambda: connected_workers(server) == 2, 60, "2 workers to connect")
    job_id = cli(server, "submit", str(spec)).stdout.strip()

    wait_for(lambda: get_job(server, job_id).progress.env_steps >= 2_000, 120, "the job to collect 2000 steps")
    w0.kill()
    wait_for(lambda: "lease expired" in server.log() and "worker=w0" in server.log(), 30, "w0's lease to expire")
    killed_at = get_job(server, job_id).progress.env_steps

    restarted = start_worker("w0")
    wait_for(lambda: connected_workers(server) == 2, 60, "the restarted worker to rejoin")
    job = wait_final(server, job_id, 600)
    assert job.state == jobs_pb2.JOB_STATE_SUCCEEDED, job.reason
    assert job.progress.env_steps >= 8_000 > killed_at
    assert server.log().count("worker connected") >= 3
    assert "collect task" in restarted.log_path.read_text(), "the restarted worker was never given work"
    assert server.alive()
