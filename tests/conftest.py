"""Cross-process test harness: a real stirl-server and real stirl-worker processes
on loopback ephemeral ports, driven through the `stirl` CLI and the gRPC API."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import grpc
import pytest

from stirl_worker.proto.stirl.v1 import jobs_pb2, jobs_pb2_grpc

ROOT = Path(__file__).resolve().parent.parent
BIN = ROOT / "target" / "debug"
EXAMPLES = ROOT / "examples"


def _venv_bin() -> Path:
    return Path(sys.executable).parent


class Server:
    """A stirl-server process with its own data folder."""

    def __init__(self, data_dir: Path, lease_ms: int = 2000):
        self.data_dir = data_dir
        self.log_path = data_dir / "server.log"
        ready = data_dir / "ready.json"
        data_dir.mkdir(parents=True, exist_ok=True)
        self._log = open(self.log_path, "ab")
        self.proc = subprocess.Popen(
            [
                str(BIN / "stirl-server"),
                "--listen", "127.0.0.1:0",
                "--metrics-listen", "127.0.0.1:0",
                "--data-dir", str(data_dir),
                "--lease-ms", str(lease_ms),
                "--heartbeat-ms", "300",
                "--ready-file", str(ready),
            ],
            stdout=self._log,
            stderr=subprocess.STDOUT,
        )
        deadline = time.time() + 30
        while not ready.exists():
            if self.proc.poll() is not None:
                raise RuntimeError(f"server exited early:\n{self.log()}")
            if time.time() > deadline:
                raise RuntimeError("server did not become ready in 30 s")
            time.sleep(0.05)
        info = json.loads(ready.read_text())
        self.addr = info["grpc"]
        self.metrics_url = f"http://{info['metrics']}/metrics"
        self.channel = grpc.insecure_channel(self.addr)
        self.jobs = jobs_pb2_grpc.JobServiceStub(self.channel)

    def log(self) -> str:
        return self.log_path.read_text(errors="replace")

    def alive(self) -> bool:
        return self.proc.poll() is None

    def metrics(self) -> str:
        import urllib.request

        with urllib.request.urlopen(self.metrics_url, timeout=5) as r:
            return r.read().decode()

    def stop(self) -> None:
        self.channel.close()
        if self.alive():
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(15)
            except subprocess.TimeoutExpired:
                self.proc.kill()
        self._log.close()


class Worker:
    def __init__(self, server: Server, worker_id: str):
        self.worker_id = worker_id
        self.log_path = server.data_dir / f"{worker_id}.log"
        self._log = open(self.log_path, "ab")
        self.proc = subprocess.Popen(
            [str(_venv_bin() / "stirl-worker"), "--server", server.addr, "--worker-id", worker_id],
            stdout=self._log,
            stderr=subprocess.STDOUT,
        )

    def kill(self) -> None:
        self.proc.send_signal(signal.SIGKILL)
        self.proc.wait(10)

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
        self._log.close()


def metric_value(text: str, name: str) -> float | None:
    """The value of one Prometheus sample, `name` including any `{labels}`."""
    for line in text.splitlines():
        parts = line.split()
        if len(parts) == 2 and parts[0] == name:
            return float(parts[1])
    return None


def wait_for(predicate, timeout: float, what: str, interval: float = 0.2):
    deadline = time.time() + timeout
    while time.time() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(interval)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


def cli(server: Server | None, *args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    if server is not None:
        env["STIRL_SERVER"] = server.addr
    env["PATH"] = f"{_venv_bin()}:{env['PATH']}"
    return subprocess.run([str(BIN / "stirl"), *args], capture_output=True, text=True, timeout=timeout, env=env)


def get_job(server: Server, job_id: str) -> jobs_pb2.Job:
    return server.jobs.GetJob(jobs_pb2.GetJobRequest(id=job_id))


FINAL = {jobs_pb2.JOB_STATE_SUCCEEDED, jobs_pb2.JOB_STATE_FAILED, jobs_pb2.JOB_STATE_CANCELLED}


def wait_final(server: Server, job_id: str, timeout: float) -> jobs_pb2.Job:
    return wait_for(lambda: (j := get_job(server, job_id)).state in FINAL and j, timeout, f"job {job_id} to finish", 0.5)


def connected_workers(server: Server) -> float:
    return metric_value(server.metrics(), "stirl_workers_connected") or 0.0


@pytest.fixture
def server(tmp_path):
    s = Server(tmp_path / "data")
    yield s
    s.stop()


@pytest.fixture
def start_worker(server):
    started: list[Worker] = []

    def start(worker_id: str) -> Worker:
        w = Worker(server, worker_id)
        started.append(w)
        return w

    yield start
    for w in started:
        w.stop()
