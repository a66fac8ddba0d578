import os
import signal
import subprocess
import sys
import time

import pytest

from stirl_worker.cli import parse_args

WORKER = [sys.executable, "-m", "stirl_worker.cli"]


def test_server_from_env(monkeypatch):
    monkeypatch.setenv("STIRL_SERVER", "example:1234")
    args = parse_args([])
    assert args.server == "example:1234" and args.max_envs == 8
    assert args.worker_id == f"{os.uname().nodename}-{os.getpid()}"
    args = parse_args(["--server", "h:1", "--exit-after-disconnect", "3", "--max-envs", "2"])
    assert (args.exit_after_disconnect, args.max_envs) == (3.0, 2)


def test_token_and_tls_flags(monkeypatch, tmp_path):
    for var in ("STIRL_WORKER_TOKEN", "STIRL_TLS_CA", "STIRL_TLS_SERVER_NAME"):
        monkeypatch.delenv(var, raising=False)
    args = parse_args(["--server", "h:1"])
    assert (args.token, args.tls_ca_pem, args.tls_server_name) == (None, None, None)
    monkeypatch.setenv("STIRL_WORKER_TOKEN", "from-env")
    assert parse_args(["--server", "h:1"]).token == "from-env"
    assert parse_args(["--server", "h:1", "--token", "from-flag"]).token == "from-flag"
    secret = tmp_path / "token"
    secret.write_text("from-file \n")  # as `kubectl create secret --from-file` may leave it
    assert parse_args(["--server", "h:1", "--token-file", str(secret)]).token == "from-file"
    monkeypatch.setenv("STIRL_WORKER_TOKEN", "")
    assert parse_args(["--server", "h:1"]).token is None
    ca = tmp_path / "ca.pem"
    ca.write_bytes(b"-----BEGIN CERTIFICATE-----\nMII...\n-----END CERTIFICATE-----\n")
    monkeypatch.setenv("STIRL_TLS_CA", str(ca))
    monkeypatch.setenv("STIRL_TLS_SERVER_NAME", "stirl.internal")
    args = parse_args(["--server", "h:1"])
    assert (args.tls_ca_pem, args.tls_server_name) == (ca.read_bytes(), "stirl.internal")


@pytest.mark.parametrize(
    "flags, message",
    [
        (["--tls-ca", "{tmp}/missing.pem"], "--tls-ca {tmp}/missing.pem: cannot read it"),
        (["--tls-ca", "{tmp}"], "--tls-ca {tmp}: cannot read it"),
        (["--tls-ca", "{tmp}/key.pem"], "--tls-ca {tmp}/key.pem: no PEM certificate in it"),
        (["--tls-server-name", "x"], "--tls-server-name needs --tls-ca"),
        (["--token-file", "{tmp}/missing"], "--token-file {tmp}/missing: cannot read it"),
        (["--token-file", "{tmp}/blank"], "--token-file {tmp}/blank is empty"),
        (["--token", "a\nb"], "the worker token must be printable ASCII without spaces"),
        (["--token", "a b"], "the worker token must be printable ASCII without spaces"),
        (["--token", "a", "--token-file", "{tmp}/blank"], "not allowed with argument"),
    ],
)
def test_bad_auth_and_tls_flags_are_usage_errors(flags, message, tmp_path, capsys):
    (tmp_path / "key.pem").write_text("-----BEGIN PRIVATE KEY-----\n")
    (tmp_path / "blank").write_text("\n")
    flags = [f.format(tmp=tmp_path) for f in flags]
    with pytest.raises(SystemExit) as exit_info:
        parse_args(["--server", "h:1", *flags])
    assert exit_info.value.code == 2
    assert message.format(tmp=tmp_path) in capsys.readouterr().err


def test_missing_tls_ca_is_a_clean_cli_error(tmp_path):
    missing = tmp_path / "nope" / "ca.pem"
    proc = subprocess.run(
        WORKER + ["--server", "127.0.0.1:1", "--tls-ca", str(missing)],
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert proc.returncode == 2
    assert f"--tls-ca {missing}: cannot read it: No such file or directory" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_server_required(monkeypatch):
    monkeypatch.delenv("STIRL_SERVER", raising=False)
    with pytest.raises(SystemExit):
        parse_args([])


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_signal_exits_cleanly(sig):
    proc = subprocess.Popen(
        WORKER + ["--server", "127.0.0.1:1", "--worker-id", "sigtest"],
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        # wait until it is in its reconnect loop
        deadline = time.monotonic() + 20
        for line in proc.stderr:
            if "reconnecting" in line or time.monotonic() > deadline:
                break
        sent = time.monotonic()
        proc.send_signal(sig)
        code = proc.wait(timeout=5)
        assert code == 0
        assert time.monotonic() - sent < 1.5
    finally:
        proc.kill()
        proc.wait()


def test_exit_after_disconnect_code_1():
    proc = subprocess.run(
        WORKER
        + ["--server", "127.0.0.1:1", "--exit-after-disconnect", "0.3", "--worker-id", "gone"],
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert proc.returncode == 1
    assert "[gone]" in proc.stderr and "giving up" in proc.stderr
