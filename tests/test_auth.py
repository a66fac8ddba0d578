"""Authentication and TLS against the real server: every RPC except health needs
the right role's token, refusals change nothing, tokens never reach a log, and a
job trains end to end over TLS."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import grpc
import pytest
from stirl.v1 import jobs_pb2
from stirl_worker.proto.stirl.v1 import worker_pb2

from conftest import BIN, EXAMPLES, Server, Worker, cli, connected_workers, make_cert, wait_for
from specs import edit_spec

REFLECTION = "/grpc.reflection.v1.ServerReflection/ServerReflectionInfo"
REFLECTION_V1ALPHA = "/grpc.reflection.v1alpha.ServerReflection/ServerReflectionInfo"


def every_rpc():
    """(path, client_streaming, server_streaming) of every stirl RPC and reflection,
    read from the descriptors so that a new RPC is covered without editing this test."""
    for file, service in ((jobs_pb2, "JobService"), (worker_pb2, "WorkerService")):
        desc = file.DESCRIPTOR.services_by_name[service]
        for m in desc.methods:
            yield f"/{desc.full_name}/{m.name}", m.client_streaming, m.server_streaming
    yield REFLECTION, True, True
    yield REFLECTION_V1ALPHA, True, True


def call(channel: grpc.Channel, path: str, client_streaming: bool, server_streaming: bool, token: str | None):
    """Calls `path` with an empty message; returns the status code."""
    md = [("authorization", f"Bearer {token}")] if token is not None else []
    raw = {"request_serializer": lambda b: b, "response_deserializer": lambda b: b}
    try:
        if client_streaming:
            # An empty stream: the server answers as soon as it sees the headers.
            for _ in channel.stream_stream(path, **raw)(iter([]), metadata=md, timeout=10):
                pass
        elif server_streaming:
            for _ in channel.unary_stream(path, **raw)(b"", metadata=md, timeout=10):
                pass
        else:
            channel.unary_unary(path, **raw)(b"", metadata=md, timeout=10)
    except grpc.RpcError as e:
        return e.code()
    return grpc.StatusCode.OK


def test_every_rpc_refuses_a_missing_or_wrong_token_and_each_role_keeps_to_its_own(server):
    channel = server.open_channel()
    rpcs = list(every_rpc())
    assert len(rpcs) >= 12, rpcs
    for path, cs, ss in rpcs:
        assert call(channel, path, cs, ss, None) == grpc.StatusCode.UNAUTHENTICATED, path
        assert call(channel, path, cs, ss, "not-the-token-0123456789") == grpc.StatusCode.UNAUTHENTICATED, path
        assert call(channel, path, cs, ss, f"{server.client_token}x") == grpc.StatusCode.UNAUTHENTICATED, path
        if path.startswith("/stirl.v1.JobService/"):
            assert call(channel, path, cs, ss, server.worker_token) == grpc.StatusCode.PERMISSION_DENIED, path
        if path.startswith("/stirl.v1.WorkerService/"):
            assert call(channel, path, cs, ss, server.client_token) == grpc.StatusCode.PERMISSION_DENIED, path

    # The refusal names the problem.
    try:
        channel.unary_unary("/stirl.v1.JobService/SubmitJob")(b"", metadata=[("authorization", f"Bearer {server.worker_token}")])
        raise AssertionError("a worker token submitted a job")
    except grpc.RpcError as e:
        assert e.code() == grpc.StatusCode.PERMISSION_DENIED
        assert e.details() == "stirl.v1.JobService: a worker token cannot call this service; use the client token"

    # Health needs no token; the right tokens pass (reflection takes either).
    assert call(channel, "/grpc.health.v1.Health/Check", False, False, None) == grpc.StatusCode.OK
    assert call(channel, REFLECTION, True, True, server.worker_token) == grpc.StatusCode.OK
    assert call(channel, REFLECTION_V1ALPHA, True, True, server.client_token) == grpc.StatusCode.OK
    assert call(channel, "/stirl.v1.JobService/ListJobs", False, False, server.client_token) == grpc.StatusCode.OK

    # Nothing the refused calls sent was acted on, and the server is fine.
    assert server.jobs.ListJobs(jobs_pb2.ListJobsRequest()).jobs == []
    assert server.alive()
    for token in (server.client_token, server.worker_token):
        assert token not in server.log()


def test_reflection_answers_v1alpha_clients_with_the_same_token_rule(server):
    """grpcio-reflection's client (and older grpcurl and Postman) speak v1alpha."""
    from grpc_reflection.v1alpha import reflection_pb2, reflection_pb2_grpc

    stub = reflection_pb2_grpc.ServerReflectionStub(server.open_channel())
    ask = lambda token: list(  # noqa: E731
        stub.ServerReflectionInfo(
            iter([reflection_pb2.ServerReflectionRequest(list_services="")]),
            metadata=[("authorization", f"Bearer {token}")],
            timeout=10,
        )
    )
    (answer,) = ask(server.worker_token)
    names = {s.name for s in answer.list_services_response.service}
    assert {"stirl.v1.JobService", "stirl.v1.WorkerService", "grpc.health.v1.Health"} <= names, names
    with pytest.raises(grpc.RpcError) as refused:
        ask("not-the-token-0123456789")
    assert refused.value.code() == grpc.StatusCode.UNAUTHENTICATED


def test_the_cli_and_a_worker_with_a_wrong_token_get_a_clear_refusal(server, tmp_path):
    result = cli(None, "--server", server.addr, "list", timeout=30)
    assert result.returncode == 1
    assert result.stderr.strip() == "error: stirl.v1.JobService: missing token (send metadata `authorization: Bearer <token>`)"

    worker = subprocess.run(
        [str(Path(sys.executable).parent / "stirl-worker"), "--server", server.addr],
        env={"PATH": "/usr/bin:/bin", "STIRL_WORKER_TOKEN": "wrong-token-0123456789"},
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert worker.returncode == 2, worker.stderr
    assert "server rejected the worker token (UNAUTHENTICATED)" in worker.stderr
    assert "wrong-token-0123456789" not in worker.stderr


def test_a_public_address_needs_tokens(tmp_path):
    result = subprocess.run(
        [str(BIN / "stirl-server"), "--listen", "0.0.0.0:0", "--metrics-listen", "off", "--data-dir", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=30,
        env={"PATH": "/usr/bin:/bin"},
    )
    assert result.returncode != 0
    assert "--listen 0.0.0.0:0 is reachable from other machines: set STIRL_CLIENT_TOKEN and STIRL_WORKER_TOKEN" in result.stderr


@pytest.fixture
def tls_server(tmp_path):
    s = Server(tmp_path / "data", tls=make_cert(tmp_path))
    yield s
    s.stop()


def test_a_job_trains_end_to_end_over_tls(tls_server, tmp_path):
    worker = Worker(tls_server, "tls-w0")
    try:
        wait_for(lambda: connected_workers(tls_server) == 1, 60, "the TLS worker to connect")
        spec = tmp_path / "tls.toml"
        spec.write_text(edit_spec(EXAMPLES / "sac" / "inverted_pendulum.toml", {"total_env_steps": 3000}))
        result = cli(tls_server, "submit", str(spec), "--watch", timeout=300)
        assert result.returncode == 0, result.stderr
        assert "succeeded" in result.stdout
        assert "env steps    3000 / 3000" in result.stdout

        # Plaintext against the TLS port fails with a readable line, not a hang.
        plain = cli(None, "--server", tls_server.addr, "list", timeout=30)
        assert plain.returncode == 1 and plain.stderr.startswith("error:"), plain.stderr
    finally:
        worker.stop()
    for token in (tls_server.client_token, tls_server.worker_token):
        assert token not in tls_server.log()
        assert token not in worker.log_path.read_text()
