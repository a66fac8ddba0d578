"""The deployment, run without Docker: the commands and environments of the server and
worker containers, read from deploy/docker-compose.yml and the Dockerfiles (so that the
test follows the files), run as local processes with tokens on; a small SAC job trains
through them, the container health check passes, and requests without a token are
refused.

What differs from the containers, and why: the conftest harness adds loopback,
ephemeral ports, a temp data folder, a ready file and shorter heartbeats and leases as
flags (which override the STIRL_* variables), and its own random pair of tokens, which
the test renders into the compose file as deploy/.env would; executables and copied
files resolve to this checkout and its venv; PATH and LD_LIBRARY_PATH are the image's
own layout and are left out.
"""

from __future__ import annotations

import os
import secrets
import subprocess
import sys
from pathlib import Path

import grpc
import pytest
from stirl.v1 import jobs_pb2, jobs_pb2_grpc

from conftest import BIN, EXAMPLES, ROOT, Server, Worker, _venv_bin, cli, connected_workers, wait_final, wait_for
from specs import edit_spec

pytest.importorskip("yaml", reason="PyYAML comes with deploy/validate.sh's tools (scripts/test.sh runs it)")
sys.path.insert(0, str(ROOT / "deploy"))
import deploy_files  # noqa: E402

DEPLOY = ROOT / "deploy"
BUDGET_STEPS = 4_000
# Where each image keeps its files; on this host the checkout and its venv stand in.
IMAGE_LAYOUT_VARS = {"PATH", "LD_LIBRARY_PATH"}


def compose_with_tokens(client: str | None = None, worker: str | None = None) -> dict:
    """The compose file as `docker compose` renders it, deploy/.env being .env.example
    with the tokens filled in (random ones unless given)."""
    env = deploy_files.read_env_file(DEPLOY / ".env.example")
    assert {"STIRL_CLIENT_TOKEN", "STIRL_WORKER_TOKEN"} <= env.keys(), ".env.example must name both tokens"
    env.update(STIRL_CLIENT_TOKEN=client or secrets.token_hex(32), STIRL_WORKER_TOKEN=worker or secrets.token_hex(32))
    return deploy_files.compose(env)


def host_argv(argv: list[str], image: deploy_files.Image) -> list[str]:
    """A container's argv with the image's executables and copied files on this host."""
    exe = Path(argv[0]).name
    if exe in ("stirl-server", "stirl"):
        first = str(BIN / exe)
    elif exe.startswith("python"):
        first = sys.executable
    else:
        first = str(_venv_bin() / exe)
    return [first, *(str(ROOT / image.copies[a]) if a in image.copies else a for a in argv[1:])]


def as_container(m: pytest.MonkeyPatch, env: dict[str, str]) -> None:
    """Makes this process's environment the container's (child processes inherit it)."""
    for key in [k for k in os.environ if k.startswith("STIRL_")]:
        m.delenv(key)
    for key, value in env.items():
        if key not in IMAGE_LAYOUT_VARS:
            m.setenv(key, value)


def test_the_compose_deployment_trains_a_job_with_tokens(tmp_path, monkeypatch):
    services = compose_with_tokens()
    server_svc = services["services"]["server"]
    server_argv, server_env = deploy_files.container(server_svc)
    server_image = deploy_files.service_image(server_svc)
    # The conftest harness runs `stirl-server FLAGS`: the container must add no arguments.
    assert [Path(a).name for a in server_argv] == ["stirl-server"], f"update this test for {server_argv}"
    assert any(v.endswith(f":{server_env['STIRL_DATA_DIR']}") for v in server_svc["volumes"]), "STIRL_DATA_DIR must be the volume"

    with monkeypatch.context() as m:
        as_container(m, server_env)
        server = Server(tmp_path / "data")  # sets its own random STIRL_*_TOKEN
    workers: list[Worker] = []
    try:
        assert "auth=true" in server.log(), server.log()
        # The compose file as rendered with the server's tokens in deploy/.env.
        services = compose_with_tokens(client=server.client_token, worker=server.worker_token)
        worker_argv, worker_env = deploy_files.container(services["services"]["worker"])
        assert deploy_files.container(services["services"]["server"])[1]["STIRL_CLIENT_TOKEN"] == server.client_token
        assert worker_env["STIRL_WORKER_TOKEN"] == server.worker_token, "workers must get the server's worker token"
        assert Path(worker_argv[0]).name == "stirl-worker" and not worker_argv[1:], f"update this test for {worker_argv}"
        grpc_port = deploy_files.port_of(server_env["STIRL_LISTEN"])
        assert worker_env["STIRL_SERVER"] == f"server:{grpc_port}", "workers must reach the server service's gRPC port"

        # Without a token the job API refuses.
        with server.open_channel() as bare, pytest.raises(grpc.RpcError) as refused:
            jobs_pb2_grpc.JobServiceStub(bare).ListJobs(jobs_pb2.ListJobsRequest(), timeout=10)
        assert refused.value.code() == grpc.StatusCode.UNAUTHENTICATED

        # The container health check, as compose runs it, against the real port.
        health_argv = host_argv(server_svc["healthcheck"]["test"][1:], server_image)
        listen_host = server_env["STIRL_LISTEN"].rsplit(":", 1)[0]
        health_env = {**server_env, "STIRL_LISTEN": f"{listen_host}:{server.addr.rsplit(':', 1)[1]}"}
        with monkeypatch.context() as m:
            as_container(m, health_env)
            health = subprocess.run(health_argv, capture_output=True, text=True, timeout=30)
        assert health.returncode == 0 and "SERVING" in health.stdout, health.stderr

        # `docker compose up --scale worker=2`.
        for i in range(2):
            with monkeypatch.context() as m:
                as_container(m, worker_env)
                workers.append(Worker(server, f"worker-{i}"))
        wait_for(lambda: connected_workers(server) == 2, 90, "2 workers to connect with the worker token")

        spec = tmp_path / "pendulum.toml"
        spec.write_text(
            edit_spec(
                EXAMPLES / "sac" / "inverted_pendulum.toml",
                {"total_env_steps": BUDGET_STEPS, "eval.every_steps": 2000, "eval.episodes": 2},
            )
        )
        submitted = cli(server, "submit", str(spec))  # with STIRL_CLIENT_TOKEN, as docs/deploy.md says
        assert submitted.returncode == 0, submitted.stderr
        job_id = submitted.stdout.strip()
        job = wait_final(server, job_id, 600)
        assert job.state == jobs_pb2.JOB_STATE_SUCCEEDED, job.reason
        assert job.progress.env_steps >= BUDGET_STEPS
        checkpoints = server.data_dir / "runs" / job_id / "checkpoints"
        assert list(checkpoints.glob("step-*/policy.safetensors")), "no policy checkpoint written"
    finally:
        for w in workers:
            w.stop()
        server.stop()

    with monkeypatch.context() as m:
        as_container(m, health_env)
        down = subprocess.run(health_argv, capture_output=True, text=True, timeout=30)
    assert down.returncode == 1, "the health check passed with the server stopped"


def test_the_server_container_refuses_to_start_without_tokens(tmp_path, monkeypatch):
    services = compose_with_tokens()
    argv, env = deploy_files.container(services["services"]["server"])
    del env["STIRL_CLIENT_TOKEN"], env["STIRL_WORKER_TOKEN"]
    assert not env["STIRL_LISTEN"].startswith("127."), "the container listens beyond loopback"
    # Port 0: nothing fixed, and the token check comes before any socket is opened.
    env.update(STIRL_LISTEN=env["STIRL_LISTEN"].rsplit(":", 1)[0] + ":0", STIRL_METRICS_LISTEN="off", STIRL_DATA_DIR=str(tmp_path))
    with monkeypatch.context() as m:
        as_container(m, env)
        run = subprocess.run(host_argv(argv, deploy_files.service_image(services["services"]["server"])), capture_output=True, text=True, timeout=60)
    assert run.returncode != 0
    assert "STIRL_CLIENT_TOKEN" in run.stderr, run.stderr


def test_compose_refuses_to_render_without_tokens():
    with pytest.raises(KeyError, match="STIRL_CLIENT_TOKEN|STIRL_WORKER_TOKEN"):
        deploy_files.compose(deploy_files.read_env_file(DEPLOY / ".env.example"))
