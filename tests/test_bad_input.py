"""Bad input gets an error naming the problem; the server and its other jobs go on."""

from __future__ import annotations

import os
import subprocess

import grpc
import numpy as np
from stirl.v1 import jobs_pb2
from stirl_worker.proto.stirl.v1 import worker_pb2

from conftest import BIN, EXAMPLES, cli, connected_workers, get_job, wait_for
from raw_session import INVERTED_PENDULUM, RawSession
from specs import edit_spec

SPEC = EXAMPLES / "sac" / "inverted_pendulum.toml"


def spec_with(tmp_path, name: str, text: str):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_bad_specs_are_refused_with_the_field_named(server, start_worker, tmp_path):
    start_worker("w0")
    wait_for(lambda: connected_workers(server) == 1, 60, "the worker to connect")
    unknown_env = cli(server, "submit", str(spec_with(tmp_path, "a.toml", edit_spec(SPEC, {"env": "InvertedPendulum-v99"}))))
    assert unknown_env.returncode == 1
    assert "invalid job spec: env: no connected worker can make `InvertedPendulum-v99` (similar: " in unknown_env.stderr
    assert "InvertedPendulum-v5" in unknown_env.stderr.split("similar:")[1]

    negative_lr = cli(server, "submit", str(spec_with(tmp_path, "b.toml", edit_spec(SPEC, {"sac.lr": -0.001}))))
    assert negative_lr.returncode == 1
    assert "invalid job spec: sac.lr: must be a positive number, got -0.001" in negative_lr.stderr

    unknown_field = cli(server, "submit", str(spec_with(tmp_path, "c.toml", edit_spec(SPEC, add={"sac.learning_rate": 0.1}))))
    assert unknown_field.returncode == 1
    assert "unknown field `learning_rate`" in unknown_field.stderr

    # A reward scale without a learned reward to scale would silently do nothing.
    stray_scale = cli(server, "submit", str(spec_with(tmp_path, "e.toml", edit_spec(SPEC, add={"reward.scale": 0.5}))))
    assert stray_scale.returncode == 1
    assert "invalid job spec: reward.scale: only applies to rl jobs with reward.checkpoint (it scales the frozen learned reward)" in stray_scale.stderr

    # One submit must not be able to make the server allocate without bound: the
    # replay ring of 10^12 rows is refused against --max-job-memory (4 GiB by default).
    huge = edit_spec(SPEC, {"total_env_steps": 10**12}, add={"sac.buffer_size": 10**12})
    too_big = cli(server, "submit", str(spec_with(tmp_path, "d.toml", huge)))
    assert too_big.returncode == 1
    assert "invalid job spec: sac.buffer_size: the learner would need " in too_big.stderr, too_big.stderr
    assert "over the server's --max-job-memory of 4.0 GiB (4294967296 bytes); lower sac.buffer_size" in too_big.stderr

    # Through the gRPC API directly, the status code is INVALID_ARGUMENT.
    try:
        server.jobs.SubmitJob(jobs_pb2.SubmitJobRequest(spec=jobs_pb2.JobSpec(kind="rl", env="Hopper-v5", sac=jobs_pb2.SacSpec(lr=-1.0))))
        raise AssertionError("a negative lr was accepted")
    except grpc.RpcError as e:
        assert e.code() == grpc.StatusCode.INVALID_ARGUMENT
        assert e.details() == "invalid job spec: sac.lr: must be a positive number, got -1"

    assert server.jobs.ListJobs(jobs_pb2.ListJobsRequest()).jobs == [], "a refused spec left a job behind"
    assert server.alive()


def rogue_batch(assign, seq: int, obs_dim: int, obs_fill: float = 0.0) -> worker_pb2.WorkerMessage:
    """A 10-transition InvertedPendulum batch whose observations are all `obs_fill`."""
    n = 10
    obs = np.full((n, obs_dim), obs_fill, "<f4")
    return worker_pb2.WorkerMessage(
        batch=worker_pb2.TransitionBatch(
            task_id=assign.task_id,
            job_id=assign.job_id,
            policy_version=0,
            seq=seq,
            n=n,
            obs_dim=obs_dim,
            act_dim=1,
            obs=obs.tobytes(),
            next_obs=obs.tobytes(),
            actions=np.zeros((n, 1), "<f4").tobytes(),
            rewards=np.ones(n, "<f4").tobytes(),
            terminated=bytes(n),
        )
    )


def test_bad_batches_are_refused_and_the_job_goes_on(server, start_worker, tmp_path):
    rogue = RawSession(server, "rogue", env=INVERTED_PENDULUM)
    try:
        wait_for(lambda: connected_workers(server) == 1, 30, "the rogue worker to connect")
        spec = spec_with(tmp_path, "s.toml", edit_spec(SPEC, {"total_env_steps": 3000}))
        job_id = cli(server, "submit", str(spec)).stdout.strip()
        assign = rogue.collect_assign()
        rogue.expect("credits")

        rogue.send(rogue_batch(assign, seq=0, obs_dim=5))
        rejected = rogue.expect("rejected")
        assert rejected.reason == "batch observation width 5 does not match the env's obs_dim 4"

        # A refused batch still uses up its sequence number.
        rogue.send(rogue_batch(assign, seq=1, obs_dim=4, obs_fill=float("nan")))
        rejected = rogue.expect("rejected")
        assert rejected.reason == "batch field `obs` holds a non-finite value (NaN or inf) in transition 0"

        # Nothing of the refused batches was counted, and the job still runs: a real worker finishes it.
        assert get_job(server, job_id).progress.env_steps == 0
        rogue.close()
        start_worker("w0")
        job = wait_for(lambda: (j := get_job(server, job_id)).state == jobs_pb2.JOB_STATE_SUCCEEDED and j, 300, "the job to finish")
        assert job.progress.env_steps == 3000
        assert "refused worker message" in server.log()
        assert server.alive()
    finally:
        rogue.close()


def test_output_into_a_closed_pipe_ends_quietly(server):
    """`stirl list | head -1`: the reader is gone before the table is written."""
    for _ in range(3):
        cli(server, "submit", str(SPEC))
    env = dict(os.environ, **server.client_env())
    proc = subprocess.Popen([str(BIN / "stirl"), "list"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
    proc.stdout.close()
    stderr = proc.stderr.read().decode()
    assert proc.wait(timeout=60) == 141, stderr
    assert stderr == "", stderr


def test_collect_from_a_job_without_an_evaluated_checkpoint_names_the_field(server, tmp_path):
    source = cli(server, "submit", str(SPEC)).stdout.strip()  # no worker: it never evaluates
    spec = tmp_path / "collect.toml"
    spec.write_text(edit_spec(EXAMPLES / "collect" / "point_maze.toml", {"collect.job": source}))
    out = cli(server, "submit", str(spec))
    assert out.returncode == 1
    assert out.stderr.strip() == f"error: invalid job spec: collect.job: job `{source}` has no evaluated checkpoint yet", out.stderr


def test_a_job_for_an_env_no_worker_has_says_why_it_waits_then_fails(server, start_worker, tmp_path):
    spec = tmp_path / "unknown_env.toml"
    spec.write_text(edit_spec(SPEC, {"env": "NoSuchEnv-v0"}))
    job_id = cli(server, "submit", str(spec)).stdout.strip()  # no worker yet: accepted
    wait_for(lambda: get_job(server, job_id).reason == "waiting for a worker that can make `NoSuchEnv-v0`", 30, "the waiting reason")
    start_worker("w0")
    wait_for(lambda: get_job(server, job_id).state == jobs_pb2.JOB_STATE_FAILED, 60, "the job to fail")
    assert get_job(server, job_id).reason == "no connected worker can make `NoSuchEnv-v0`; start a worker that has it, then submit again"
    assert server.alive()
