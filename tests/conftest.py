"""Cross-process test harness: a real stirl-server and real stirl-worker processes
on loopback ephemeral ports, driven through the `stirl` CLI and the gRPC API."""

from __future__ import annotations

import json
import os
import secrets
import signal
import subprocess
import sys
import time
from pathlib import Path

import grpc
import pytest
from stirl.v1 import jobs_pb2, jobs_pb2_grpc

ROOT = Path(__file__).resolve().parent.parent
BIN = ROOT / "target" / "debug"
EXAMPLES = ROOT / "examples"


def bench_python() -> Path:
    """Python of the SB3 venv that the slow comparisons with Stable-Baselines3 need."""
    python = Path(os.environ.get("BENCH_VENV", ROOT / ".bench-venv")) / "bin" / "python"
    if not python.exists():
        pytest.fail(f"{python} is missing: make the SB3 venv with `bash bench/setup_venv.sh`")
    return python


def _venv_bin() -> Path:
    return Path(sys.executable).parent


class _Bearer(grpc.UnaryUnaryClientInterceptor, grpc.UnaryStreamClientInterceptor):
    """Adds `authorization: Bearer <token>` to every call on a channel."""

    def __init__(self, token: str):
        self._md = ("authorization", f"Bearer {token}")

    def _with_token(self, details):
        md = list(details.metadata or []) + [self._md]
        return details._replace(metadata=md)

    def intercept_unary_unary(self, continuation, details, request):
        return continuation(self._with_token(details), request)

    def intercept_unary_stream(self, continuation, details, request):
        return continuation(self._with_token(details), request)


def make_cert(folder: Path) -> tuple[Path, Path, Path]:
    """A test CA and a server certificate it signed for localhost and 127.0.0.1:
    (ca, cert, key). rustls refuses a self-signed CA certificate as a server's own."""
    ca, ca_key = folder / "ca.pem", folder / "ca-key.pem"
    cert, key, csr, ext = folder / "cert.pem", folder / "key.pem", folder / "server.csr", folder / "ext.cnf"
    run = lambda *args: subprocess.run(["openssl", *args], check=True, capture_output=True)  # noqa: E731
    run("req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "1", "-subj", "/CN=stirl test CA", "-keyout", str(ca_key), "-out", str(ca))
    run("req", "-newkey", "rsa:2048", "-nodes", "-subj", "/CN=localhost", "-keyout", str(key), "-out", str(csr))
    ext.write_text("basicConstraints=CA:FALSE\nsubjectAltName=DNS:localhost,IP:127.0.0.1\n")
    run("x509", "-req", "-in", str(csr), "-CA", str(ca), "-CAkey", str(ca_key), "-CAcreateserial", "-days", "1", "-extfile", str(ext), "-out", str(cert))
    return ca, cert, key


class Server:
    """A stirl-server process with its own data folder, its own random client and
    worker tokens, and optionally TLS (what `make_cert` returns)."""

    def __init__(self, data_dir: Path, lease_ms: int = 2000, tls: tuple[Path, Path, Path] | None = None):
        self.data_dir = data_dir
        self.lease_ms = lease_ms
        self.client_token = secrets.token_hex(16)
        self.worker_token = secrets.token_hex(16)
        self.tls = tls
        self.tls_ca = tls[0] if tls else None
        self.log_path = data_dir / "server.log"
        data_dir.mkdir(parents=True, exist_ok=True)
        self._log = open(self.log_path, "ab")
        self._launch("127.0.0.1:0")

    def _launch(self, listen: str) -> None:
        ready = self.data_dir / "ready.json"
        ready.unlink(missing_ok=True)  # a restart must not read the previous process's file
        tls = self.tls
        self.proc = subprocess.Popen(
            [
                str(BIN / "stirl-server"),
                "--listen",
                listen,
                "--metrics-listen",
                "127.0.0.1:0",
                "--data-dir",
                str(self.data_dir),
                "--lease-ms",
                str(self.lease_ms),
                "--heartbeat-ms",
                "300",
                "--ready-file",
                str(ready),
                *(["--tls-cert", str(tls[1]), "--tls-key", str(tls[2])] if tls else []),
            ],
            stdout=self._log,
            stderr=subprocess.STDOUT,
            env={**os.environ, "STIRL_CLIENT_TOKEN": self.client_token, "STIRL_WORKER_TOKEN": self.worker_token},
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
        self.channel = self.open_channel()
        self.jobs = jobs_pb2_grpc.JobServiceStub(grpc.intercept_channel(self.channel, _Bearer(self.client_token)))

    def restart(self, sig: int = signal.SIGTERM) -> int:
        """Sends `sig` (SIGTERM, or SIGKILL for a crash), waits for the server to exit, and
        starts it again on the same data folder, gRPC address and tokens, so running
        workers can reconnect. Returns the old process's exit code."""
        self.channel.close()
        self.proc.send_signal(sig)
        code = self.proc.wait(30)
        self._launch(self.addr)
        return code

    def open_channel(self, options=()) -> grpc.Channel:
        """A channel with no token (TLS if the server has it)."""
        if self.tls_ca is None:
            return grpc.insecure_channel(self.addr, options=options)
        return grpc.secure_channel(self.addr, grpc.ssl_channel_credentials(self.tls_ca.read_bytes()), options=options)

    def client_env(self) -> dict[str, str]:
        """What the `stirl` CLI needs to reach this server."""
        env = {"STIRL_SERVER": self.addr, "STIRL_CLIENT_TOKEN": self.client_token}
        if self.tls_ca is not None:
            env["STIRL_TLS_CA"] = str(self.tls_ca)
        return env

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
    def __init__(self, server: Server, worker_id: str, *extra_args: str):
        """`extra_args` go to stirl-worker as they are (e.g. "--log-level", "debug")."""
        self.worker_id = worker_id
        self.log_path = server.data_dir / f"{worker_id}.log"
        # Restarts of the same worker id append to one log; this process's part starts here.
        self.log_offset = self.log_path.stat().st_size if self.log_path.exists() else 0
        self._log = open(self.log_path, "ab")
        env = {**os.environ, "STIRL_WORKER_TOKEN": server.worker_token}
        if server.tls_ca is not None:
            env["STIRL_TLS_CA"] = str(server.tls_ca)
        self.proc = subprocess.Popen(
            [str(_venv_bin() / "stirl-worker"), "--server", server.addr, "--worker-id", worker_id, *extra_args],
            stdout=self._log,
            stderr=subprocess.STDOUT,
            env=env,
        )

    def own_log(self) -> str:
        """What this process (not an earlier one with the same id) has logged."""
        with open(self.log_path, "rb") as f:
            f.seek(self.log_offset)
            return f.read().decode(errors="replace")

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


def read_jsonl(path: Path) -> list[dict]:
    """The complete lines of a JSON-lines file that the server may be appending to: a
    line still being written (no newline yet) is left for the next read."""
    text = path.read_text() if path.exists() else ""
    return [json.loads(line) for line in text.split("\n")[:-1] if line]


def wait_for(predicate, timeout: float, what: str, interval: float = 0.2):
    deadline = time.time() + timeout
    while time.time() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(interval)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


def cli_env(server: Server | None = None) -> dict[str, str]:
    """The environment the `stirl` CLI runs in: the caller's, the server's client settings,
    and the test venv first on PATH (embedded mode starts `stirl-worker` from it)."""
    env = dict(os.environ)
    if server is not None:
        env.update(server.client_env())
    env["PATH"] = f"{_venv_bin()}:{env['PATH']}"
    return env


def cli(server: Server | None, *args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([str(BIN / "stirl"), *args], capture_output=True, text=True, timeout=timeout, env=cli_env(server))


def study_report(tmp_path: Path, *args: str, timeout: float) -> dict:
    """Runs `stirl study ARGS` in embedded mode with 2 workers under `tmp_path`,
    prints its table, asserts exit 0 and returns its report.json."""
    out = tmp_path / "report"
    done = cli(None, "study", *args, "--workers", "2", "--data-dir", str(tmp_path / "data"), "--output-dir", str(out), timeout=timeout)
    print(done.stdout)
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads((out / "report.json").read_text())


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
