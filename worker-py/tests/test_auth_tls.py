"""The worker token (bearer metadata), its rejection, and TLS against the fake server."""

import logging
import shutil
import subprocess
import sys
import time

import grpc
import pytest

import helpers
from fake_server import FakeServer
from stirl_worker.proto.stirl.v1 import worker_pb2 as pb

TOKEN = "s3cret-Tok3n.for_tests"
REJECTED = "server rejected the worker token ({}): check STIRL_WORKER_TOKEN"


def start_worker(address: str, **kw):
    return helpers.start_worker(address, worker_id="auth-worker", max_envs=1, **kw)


def session_then_stop(server: FakeServer, thread, result) -> None:
    server.expect("hello")
    server.send(welcome=pb.Welcome(heartbeat_ms=100, lease_ms=1000))
    server.send(stop=pb.Stop(reason="test over"))
    thread.join(5)
    assert not thread.is_alive() and result == [0]
    server.expect("closed")


def authorization(metadata) -> list[str]:
    return [value for key, value in metadata if key == "authorization"]


def self_signed(tmp_path, name: str, san: str) -> tuple[bytes, bytes]:
    """(PEM key, PEM cert) of a fresh self-signed certificate, which is also its own CA."""
    if shutil.which("openssl") is None:
        pytest.skip("the openssl CLI is not installed: cannot make a test certificate")
    key, cert = tmp_path / f"{name}.key", tmp_path / f"{name}.pem"
    subprocess.run(
        ["openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "1"]
        + ["-subj", f"/CN={name}", "-addext", f"subjectAltName={san}"]
        + ["-keyout", str(key), "-out", str(cert)],
        check=True,
        capture_output=True,
    )
    return key.read_bytes(), cert.read_bytes()


def test_token_is_sent_as_bearer_metadata():
    server = FakeServer(token=TOKEN)
    try:
        _, thread, result = start_worker(server.address, token=TOKEN)
        session_then_stop(server, thread, result)
        assert authorization(server.metadata[0]) == [f"Bearer {TOKEN}"]
    finally:
        server.stop()


def test_no_token_no_authorization_metadata():
    server = FakeServer()
    try:
        _, thread, result = start_worker(server.address)
        session_then_stop(server, thread, result)
        assert authorization(server.metadata[0]) == []
    finally:
        server.stop()


@pytest.mark.parametrize(
    "code", [grpc.StatusCode.UNAUTHENTICATED, grpc.StatusCode.PERMISSION_DENIED]
)
@pytest.mark.parametrize("token", ["wrong-" + TOKEN, None])
def test_rejected_token_exits_2_without_retrying(code, token, caplog):
    caplog.set_level(logging.DEBUG)
    server = FakeServer(token=TOKEN, reject_code=code)
    try:
        start = time.monotonic()
        worker, thread, result = start_worker(server.address, token=token)
        thread.join(5)
        assert not thread.is_alive() and result == [2]
        assert time.monotonic() - start < 3
        assert len(server.metadata) == 1  # one attempt, no reconnect loop
    finally:
        server.stop()
    errors = [r.getMessage() for r in caplog.records if r.levelno >= logging.ERROR]
    assert errors == [REJECTED.format(code.name)]
    assert "reconnecting" not in caplog.text
    assert TOKEN not in caplog.text
    assert TOKEN not in repr(worker.config)


def test_cli_rejected_token_exits_2_and_never_logs_it(monkeypatch):
    server = FakeServer(token="the-right-one")
    monkeypatch.setenv("STIRL_WORKER_TOKEN", TOKEN)
    try:
        proc = subprocess.run(
            [sys.executable, "-m", "stirl_worker.cli", "--server", server.address]
            + ["--log-level", "debug", "--exit-after-disconnect", "10"],
            capture_output=True,
            text=True,
            timeout=60,
        )
    finally:
        server.stop()
    assert proc.returncode == 2, proc.stderr
    assert REJECTED.format("UNAUTHENTICATED") in proc.stderr
    assert "with token" in proc.stderr
    assert TOKEN not in proc.stderr + proc.stdout
    assert authorization(server.metadata[0]) == [f"Bearer {TOKEN}"]


def test_tls_end_to_end_with_token(tmp_path):
    key, cert = self_signed(tmp_path, "localhost", "DNS:localhost,IP:127.0.0.1")
    server = FakeServer(token=TOKEN, tls=(key, cert))
    try:
        for address in (server.address, f"localhost:{server.port}"):
            _, thread, result = start_worker(address, token=TOKEN, tls_ca=cert)
            session_then_stop(server, thread, result)
        assert [authorization(m) for m in server.metadata] == [[f"Bearer {TOKEN}"]] * 2
    finally:
        server.stop()


def test_tls_server_name_override(tmp_path):
    key, cert = self_signed(tmp_path, "stirl.test", "DNS:stirl.test")
    server = FakeServer(tls=(key, cert))
    try:
        # The certificate does not name 127.0.0.1: the handshake fails, which is retried.
        _, thread, result = start_worker(server.address, tls_ca=cert, exit_after_disconnect_s=0.5)
        thread.join(5)
        assert result == [1] and server.metadata == []
        _, thread, result = start_worker(server.address, tls_ca=cert, tls_server_name="stirl.test")
        session_then_stop(server, thread, result)
    finally:
        server.stop()
