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
