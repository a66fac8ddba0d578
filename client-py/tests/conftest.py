"""The harness of the end-to-end tests, after tests/conftest.py at the repository root:
a real `stirl server` on a free loopback port with its own data folder and random
client and worker tokens, and one real `stirl-worker`. Both are started once per test
session and shared, so the suite runs one server and one worker at a time (a 2-core
machine). The unit tests use none of this; only tests that ask for these fixtures start
anything."""

from __future__ import annotations

import json
import os
import re
import secrets
import signal
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

import stirl

ROOT = Path(__file__).resolve().parents[2]
BIN = ROOT / "target" / "debug"
EXAMPLES = ROOT / "examples"
DEMONSTRATION = EXAMPLES / "demo" / "point_maze_expert.npz"
# Port 0 for gRPC and /metrics (the ready file names both); a short lease and heartbeat,
# as the root suite's servers have, so a worker that goes away is noticed within seconds.
FLAGS = "--listen 127.0.0.1:0 --metrics-listen 127.0.0.1:0 --lease-ms 2000 --heartbeat-ms 300"
# Variables that would point the client or the CLI elsewhere than the test server.
STIRL_VARIABLES = ("STIRL_SERVER", "STIRL_CLIENT_TOKEN", "STIRL_TLS_CA", "STIRL_TLS_SERVER_NAME")


def wait_for(predicate, timeout: float, what: str, interval: float = 0.2):
    deadline = time.time() + timeout
    while time.time() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(interval)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


class Server:
    """`target/debug/stirl server` with its own data folder and tokens."""

    def __init__(self, data_dir: Path):
        self.data_dir = data_dir
        self.client_token = secrets.token_hex(16)
        self.worker_token = secrets.token_hex(16)
        data_dir.mkdir(parents=True, exist_ok=True)
        self.log_path = data_dir / "server.log"
        ready = data_dir / "ready.json"
        # The child keeps its own copy of the log's descriptor, so this one can close at once.
        with open(self.log_path, "ab") as log:
            self.proc = subprocess.Popen(
                [
                    str(BIN / "stirl"),
                    "server",
                    *FLAGS.split(),
                    "--data-dir",
                    str(data_dir),
                    "--ready-file",
                    str(ready),
                ],
                stdout=log,
                stderr=subprocess.STDOUT,
                env={
                    **os.environ,
                    "STIRL_CLIENT_TOKEN": self.client_token,
                    "STIRL_WORKER_TOKEN": self.worker_token,
                },
            )
        wait_for(lambda: ready.exists() or self.proc.poll() is not None, 60, "the server to listen")
        if self.proc.poll() is not None:
            raise RuntimeError(f"the server exited early:\n{self.log()}")
        info = json.loads(ready.read_text())
        self.addr = info["grpc"]
        self.metrics_url = f"http://{info['metrics']}/metrics"

    def client(self, **kwargs) -> stirl.Client:
        return stirl.Client(
            server=self.addr, token=kwargs.pop("token", self.client_token), **kwargs
        )

    def connected_workers(self) -> float:
        with urllib.request.urlopen(self.metrics_url, timeout=5) as r:
            m = re.search(r"^stirl_workers_connected (\S+)$", r.read().decode(), re.M)
        return float(m.group(1)) if m else 0.0

    def cli(self, *args: str, timeout: float = 300) -> subprocess.CompletedProcess:
        """The Rust CLI against this server, as a user runs it."""
        env = {**os.environ, "STIRL_SERVER": self.addr, "STIRL_CLIENT_TOKEN": self.client_token}
        env["PATH"] = f"{Path(sys.executable).parent}:{env['PATH']}"
        return subprocess.run(
            [str(BIN / "stirl"), *args], capture_output=True, text=True, timeout=timeout, env=env
        )

    def log(self) -> str:
        return self.log_path.read_text(errors="replace")

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(20)
            except subprocess.TimeoutExpired:
                self.proc.kill()


@pytest.fixture(scope="session", autouse=True)
def no_stirl_environment():
    """The tests name their server; a user's STIRL_* must not send them elsewhere."""
    saved = {k: os.environ.pop(k) for k in STIRL_VARIABLES if k in os.environ}
    yield
    os.environ.update(saved)


@pytest.fixture(scope="session")
def server(tmp_path_factory):
    s = Server(tmp_path_factory.mktemp("stirl") / "data")
    yield s
    s.stop()


@pytest.fixture(scope="session")
def worker(server):
    """One `stirl-worker` (from this interpreter's venv), connected."""
    with open(server.data_dir / "worker.log", "ab") as log:
        proc = subprocess.Popen(
            [
                str(Path(sys.executable).parent / "stirl-worker"),
                "--server",
                server.addr,
                "--worker-id",
                "w0",
            ],
            stdout=log,
            stderr=subprocess.STDOUT,
            env={**os.environ, "STIRL_WORKER_TOKEN": server.worker_token},
        )
    wait_for(lambda: server.connected_workers() == 1, 60, "the worker to connect")
    yield proc
    proc.send_signal(signal.SIGTERM)
    try:
        proc.wait(15)
    except subprocess.TimeoutExpired:
        proc.kill()


@pytest.fixture(scope="session")
def client(server):
    with server.client() as c:
        yield c


def finish(client: stirl.Client, job: stirl.Job) -> stirl.Job:
    """Watches a job to its end and returns its final record."""
    last = None
    for event in client.watch(job):
        last = event.job
    assert last is not None and last.done, last
    return last


@pytest.fixture(scope="session")
def dataset(client, worker) -> str:
    """The shipped demonstration, imported through the client: its id."""
    return client.datasets.import_(DEMONSTRATION, env="stirl/PointMaze-v0").id


@pytest.fixture(scope="session")
def irl_job(client, dataset) -> stirl.Job:
    """ST-IRL as examples/irl/point_maze_st_irl.toml at a smoke budget (2 iterations of
    20 critic steps), its reward on (x, y) only: a finished job with two reward
    checkpoints, with obs_norm, the tanh bound and `inputs`."""
    import tomllib

    spec = tomllib.loads((EXAMPLES / "irl" / "point_maze_st_irl.toml").read_text())
    spec["dataset"] = dataset
    spec["irl"].update(iterations=2, disc_iters=20)
    spec["reward"]["inputs"] = [0, 1]
    job = finish(client, client.submit(spec))
    assert job.state == "succeeded", job.reason
    return job


@pytest.fixture(scope="session")
def rl_job(client, worker) -> tuple[stirl.Job, list[stirl.Event]]:
    """SAC on InvertedPendulum-v5 as examples/sac/inverted_pendulum.toml, for 3 000 env
    steps with one evaluation, at the end: the finished job, and every event its watch
    gave from the submit on."""
    import tomllib

    table = tomllib.loads((EXAMPLES / "sac" / "inverted_pendulum.toml").read_text())
    table["total_env_steps"] = 3000
    table["eval"]["every_steps"] = 100_000
    events = list(client.watch(client.submit(table)))
    assert events[-1].job.state == "succeeded", events[-1].job.reason
    return events[-1].job, events
