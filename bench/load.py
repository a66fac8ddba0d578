"""Benchmark (c): server load with many concurrent workers on loopback.

One real `stirl-server` (own temp data dir, ephemeral ports) and N real
`stirl-worker` processes (`--max-envs 1`) share `--jobs` `rl` jobs on a cheap
env. After every worker is connected and collecting, and the workers are spread over
the jobs within one of each other (or --settle-timeout has passed), it waits
--warmup seconds and measures over a fixed wall-clock window:

- throughput: env steps accepted by the server (and ingested by the learners)
  per second, per job and in total, from `GetJob` progress (`env_steps` paired with the server's own
  `updated_unix_ms` stamp of the same publish, so the rate is not blurred by the
  500 ms publish period), cross-checked against `stirl_env_steps_total` on
  `/metrics`;
- fairness: Jain's index (sum x)^2 / (n sum x^2) and min/max over workers and
  over jobs. The server has no per-worker counter, so per-worker steps come from
  the workers' own debug log lines ("task T: sent N transitions ..."), counted
  between the log sizes at the window's start and end, and attributed to a job
  through the task's "collect task T: job J" line. They are steps sent; refused
  batches are counted apart ("server rejected ...") and the sum is checked
  against the server's accepted steps;
- the server's CPU (utime + stime from /proc/PID/stat, as cores used), its RSS
  (VmRSS sampled every second: peak in the window and final; VmHWM, the peak
  since start) and, for context, the workers' total CPU, RSS and PSS.

The default jobs stay in SAC's uniform-random phase for the whole run
(`learning_starts` just under a budget they never reach), so no gradient step
and no policy push competes with the gRPC and dispatch path being measured;
`--utd X` turns learning on (learning_starts 1000, update_to_data X).

Env: `Pendulum-v1` by default. It is the cheaper of the two suggested envs per
step (about 16 us against 25-28 us for `stirl/PointMaze-v0`, a 5-substep MuJoCo
model, measured on the 2-vCPU machine), its rows are smaller (obs 3, act 1) and
it does not load MuJoCo, which keeps the workers' memory down.

    .venv/bin/python bench/load.py [--workers 64] [--jobs 2] [--seconds 60] [--json out.json]

Every child runs in a process group of its own kind (server; workers) and gets
SIGTERM when this script dies (PR_SET_PDEATHSIG, through setpriv); on exit, Ctrl-C, SIGTERM or
an error the workers' group is stopped (SIGTERM, then SIGKILL), the jobs are
cancelled and the server is stopped the same way.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import urllib.request
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import grpc
from stirl.v1 import jobs_pb2, jobs_pb2_grpc

sys.path.insert(0, str(Path(__file__).resolve().parent))
from workers import binary  # bench/workers.py: finds the built binaries

CLK_TCK = os.sysconf("SC_CLK_TCK")
BUDGET = 1_000_000_000  # env steps per job: never reached during a run
SENT = re.compile(r"task (\d+): sent (\d+) transitions in (\d+) message")
REJECTED = re.compile(r"server rejected a message for task")
COLLECT = re.compile(r"collect task (\d+): job (\S+),")
RECONNECT = re.compile(r"reconnecting to ")
REPLACED = re.compile(r"collect task \d+ replaced by \d+")


# --------------------------------------------------------------------------- processes

# util-linux's setpriv sets PR_SET_PDEATHSIG and then execs the command in place, so
# each child gets SIGTERM if this script dies without cleaning up (even from SIGKILL).
# It is not a preexec_fn: forking Python code next to gRPC's threads is unsafe.
SETPRIV = shutil.which("setpriv")


def spawn(cmd: list[str], log: Path, pgid: int) -> subprocess.Popen:
    """Starts `cmd` with stdout+stderr to `log`, in process group `pgid` (0: a new one)."""
    if SETPRIV:
        cmd = [SETPRIV, "--pdeathsig", "TERM", "--", *cmd]
    with open(log, "ab") as f:
        return subprocess.Popen(cmd, stdout=f, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, process_group=pgid, env=child_env())


def child_env(**extra: str) -> dict[str, str]:
    """This environment without any STIRL_* setting (tokens, TLS, addresses), plus `extra`."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("STIRL_")}
    env.update(extra)
    return env


def stop_group(procs: list[subprocess.Popen], grace: float) -> None:
    """SIGTERM the process group of `procs` (and each of them), wait, then SIGKILL what is left."""
    alive = [p for p in procs if p.poll() is None]
    if not alive:
        return
    pgids = {os.getpgid(p.pid) for p in alive if _exists(p.pid)}
    for g in pgids:
        _signal_group(g, signal.SIGTERM)
    for p in alive:
        _signal(p, signal.SIGTERM)
    deadline = time.monotonic() + grace
    for p in alive:
        try:
            p.wait(max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            pass
    left = [p for p in alive if p.poll() is None]
    for g in pgids:
        if left:
            _signal_group(g, signal.SIGKILL)
    for p in left:
        _signal(p, signal.SIGKILL)
        p.wait(5)


def _exists(pid: int) -> bool:
    try:
        os.getpgid(pid)
        return True
    except ProcessLookupError:
        return False


def _signal_group(pgid: int, sig: int) -> None:
    try:
        os.killpg(pgid, sig)
    except (ProcessLookupError, PermissionError):
        pass


def _signal(p: subprocess.Popen, sig: int) -> None:
    try:
        p.send_signal(sig)
    except ProcessLookupError:
        pass


def _raise_interrupt(signum, _frame):
    raise KeyboardInterrupt(signal.Signals(signum).name)


# --------------------------------------------------------------------------- /proc


def cpu_seconds(pid: int) -> float | None:
    """utime + stime of a process (all its threads), in seconds."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = stat[stat.rindex(")") + 2 :].split()  # after "pid (comm) "; field 3 is fields[0]
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def status_kib(pid: int, key: str) -> int | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith(key + ":"):
                return int(line.split()[1])
    except OSError:
        pass
    return None


def pss_kib(pid: int) -> int | None:
    try:
        for line in Path(f"/proc/{pid}/smaps_rollup").read_text().splitlines():
            if line.startswith("Pss:"):
                return int(line.split()[1])
    except OSError:
        pass
    return None


def machine_busy() -> tuple[float, float]:
    """(busy, total) jiffies of all CPUs from /proc/stat."""
    v = [int(x) for x in Path("/proc/stat").read_text().splitlines()[0].split()[1:]]
    idle = v[3] + v[4]  # idle + iowait
    total = sum(v[:8])  # leave out guest, already in user
    return total - idle, total


# --------------------------------------------------------------------------- server access


@dataclass
class Server:
    proc: subprocess.Popen
    addr: str
    metrics_url: str
    stub: jobs_pb2_grpc.JobServiceStub
    log: Path

    def metrics(self) -> str:
        with urllib.request.urlopen(self.metrics_url, timeout=10) as r:
            return r.read().decode()


def metric(text: str, name: str) -> float | None:
    """One Prometheus sample, `name` with any `{labels}` (tests/conftest.py's metric_value)."""
    for line in text.splitlines():
        parts = line.split()
        if len(parts) == 2 and parts[0] == name:
            return float(parts[1])
    return None


def metric_sum(text: str, prefix: str) -> float:
    return sum(float(l.split()[-1]) for l in text.splitlines() if l.startswith(prefix) and not l.startswith("#"))


def start_server(tmp: Path) -> Server:
    ready = tmp / "ready.json"
    log = tmp / "server.log"
    proc = spawn([binary("stirl-server"), "--listen", "127.0.0.1:0", "--metrics-listen", "127.0.0.1:0", "--data-dir", str(tmp / "data"), "--ready-file", str(ready)], log, 0)
    deadline = time.monotonic() + 60
    while not ready.exists():
        if proc.poll() is not None:
            raise RuntimeError(f"stirl-server exited with {proc.returncode}:\n{log.read_text(errors='replace')[-3000:]}")
        if time.monotonic() > deadline:
            raise RuntimeError("stirl-server did not write its ready file within 60 s")
        time.sleep(0.05)
    time.sleep(0.05)  # the file is written atomically, but be kind to a slow writer
    info = json.loads(ready.read_text())
    stub = jobs_pb2_grpc.JobServiceStub(grpc.insecure_channel(info["grpc"]))
    return Server(proc, info["grpc"], f"http://{info['metrics']}/metrics", stub, log)


def job_spec_toml(k: int, args: argparse.Namespace) -> str:
    learning = args.utd > 0
    return f"""# bench/load.py job {k}: {"SAC with a low update-to-data ratio" if learning else "uniform random actions for the whole run (no learner work)"}
kind = "rl"
name = "load-{k}"
env = "{args.env}"
seed = {k}
total_env_steps = {BUDGET}

[sac]
hidden = [64, 64]
batch_size = 256
buffer_size = 100000
learning_starts = {1000 if learning else BUDGET - 1}
update_to_data = {args.utd if learning else 1.0}
rate_tolerance = {max(1000, 4 * args.batch_steps)}

[rollout]
envs_per_worker = 1
batch_steps = {args.batch_steps}

[eval]
every_steps = {BUDGET}
episodes = 1

[learner]
threads = 1
"""


def learner_note(args: argparse.Namespace) -> str:
    if args.utd > 0:
        return f"SAC 64-64, batch 256, learning_starts 1000, update_to_data {args.utd}, push_every 100 (default), 1 learner thread per job"
    return "no gradient steps: learning_starts = budget - 1 (uniform random actions, policy v0, no pushes); SAC 64-64 allocated, buffer 100k"


# --------------------------------------------------------------------------- worker logs


@dataclass
class WorkerStats:
    worker_id: str
    log: Path
    task_job: dict[str, str] = field(default_factory=dict)  # collect task id -> job
    job: str = "-"  # the job of its collect task at the window's end
    sent_steps: int = 0
    steps_by_job: Counter = field(default_factory=Counter)
    sent_msgs: int = 0
    rejected: int = 0
    reconnects: int = 0
    moves: int = 0  # collect tasks replaced during the window


def log_slice(path: Path, start: int, end: int) -> list[str]:
    """Whole lines written between byte offsets `start` and `end` (a line cut by `start`
    belongs to the time before, one cut by `end` to the time after)."""
    with open(path, "rb") as f:
        if start > 0:
            f.seek(start - 1)
            if f.read(1) != b"\n":
                f.readline()  # skip the rest of a line that started before the window
        else:
            f.seek(0)
        data = f.read(max(0, end - f.tell()))
    text = data.decode(errors="replace")
    if not text.endswith("\n"):
        text = text[: text.rfind("\n") + 1]
    return text.splitlines()


def jain(xs: list[float]) -> float:
    s, sq = sum(xs), sum(x * x for x in xs)
    return (s * s) / (len(xs) * sq) if sq > 0 else float("nan")


def min_max(xs: list[float]) -> float:
    return min(xs) / max(xs) if xs and max(xs) > 0 else float("nan")


# --------------------------------------------------------------------------- the run


@dataclass
class Run:
    server: Server | None = None
    workers: list[subprocess.Popen] = field(default_factory=list)
    job_ids: list[str] = field(default_factory=list)

    def cancel_jobs(self) -> None:
        """Best effort, so the server stops without checkpointing them."""
        if self.server is None or self.server.proc.poll() is not None:
            return
        for j in self.job_ids:
            try:
                self.server.stub.CancelJob(jobs_pb2.CancelJobRequest(id=j), timeout=5)
            except grpc.RpcError:
                pass


def run(args: argparse.Namespace, tmp: Path, state: Run) -> dict:
    t_start = time.monotonic()
    load_before = os.getloadavg()
    server = state.server = start_server(tmp)
    print(f"server {server.addr} (pid {server.proc.pid}, {binary('stirl-server')}); metrics {server.metrics_url}", flush=True)

    venv_bin = Path(sys.executable).parent
    logs = tmp / "workers"
    logs.mkdir()
    stats: list[WorkerStats] = []
    pgid = 0
    for i in range(args.workers):
        wid = f"load-{i:03d}"
        log = logs / f"{wid}.log"
        p = spawn([str(venv_bin / "stirl-worker"), "--server", server.addr, "--worker-id", wid, "--max-envs", "1", "--log-level", "debug", "--exit-after-disconnect", "15"], log, pgid)
        if pgid == 0:
            pgid = p.pid
        state.workers.append(p)
        stats.append(WorkerStats(wid, log))
    print(f"started {args.workers} workers (process group {pgid}); waiting for them to connect", flush=True)

    deadline = time.monotonic() + args.connect_timeout
    connected = 0.0
    while connected < args.workers:
        check_alive(server, state.workers)
        if time.monotonic() > deadline:
            raise RuntimeError(f"only {connected:.0f} of {args.workers} workers connected within {args.connect_timeout} s")
        time.sleep(0.5)
        connected = metric(server.metrics(), "stirl_workers_connected") or 0.0
    t_connected = time.monotonic() - t_start
    print(f"all {args.workers} workers connected after {t_connected:.1f} s", flush=True)

    job_ids = []
    env = child_env(STIRL_SERVER=server.addr)
    for k in range(args.jobs):
        spec = tmp / f"job-{k}.toml"
        spec.write_text(job_spec_toml(k, args))
        out = subprocess.run([binary("stirl"), "submit", str(spec)], capture_output=True, text=True, env=env, timeout=60, check=False)
        if out.returncode != 0:
            raise RuntimeError(f"stirl submit {spec.name} failed: {out.stderr.strip()}")
        job_ids.append(out.stdout.strip().splitlines()[-1])
        state.job_ids.append(job_ids[-1])
    print(f"submitted {args.jobs} rl jobs on {args.env}: {' '.join(job_ids)}", flush=True)

    # Steady state: every job running, every worker holding a collect task, and the
    # workers spread over the jobs as evenly as the dispatcher aims for (counts within 1).
    t_submit = time.monotonic()
    deadline = t_submit + args.settle_timeout
    balanced_after = None
    while True:
        check_alive(server, state.workers)
        jobs = [server.stub.GetJob(jobs_pb2.GetJobRequest(id=j)) for j in job_ids]
        bad = [j for j in jobs if j.state > jobs_pb2.JOB_STATE_RUNNING]
        if bad:
            raise RuntimeError(f"job {bad[0].id} ended early: {jobs_pb2.JobState.Name(bad[0].state)} {bad[0].reason}")
        counts = [j.progress.workers for j in jobs]
        running = all(j.state == jobs_pb2.JOB_STATE_RUNNING for j in jobs)
        if running and sum(counts) >= args.workers and max(counts) - min(counts) <= 1:
            balanced_after = time.monotonic() - t_submit
            break
        if time.monotonic() > deadline:
            break
        time.sleep(0.5)
    split = "/".join(map(str, counts))
    if balanced_after is None:
        print(f"warning: {args.settle_timeout:g} s after submitting, workers per job are {split} ({sum(counts)} of {args.workers} collecting); measuring anyway", flush=True)
    else:
        print(f"jobs running, workers per job {split} after {balanced_after:.1f} s", flush=True)
    print(f"warm-up {args.warmup:g} s, then a {args.seconds:g} s window", flush=True)
    time.sleep(args.warmup)

    # ---- window
    def snapshot():
        return {
            "mono": time.monotonic(),
            "jobs": {j: server.stub.GetJob(jobs_pb2.GetJobRequest(id=j)) for j in job_ids},
            "metrics": server.metrics(),
            "server_cpu": cpu_seconds(server.proc.pid),
            "worker_cpu": sum(c for p in state.workers if (c := cpu_seconds(p.pid)) is not None),
            "machine": machine_busy(),
            "offsets": [s.log.stat().st_size for s in stats],
        }

    s0 = snapshot()
    job_samples: dict[str, list[tuple[int, int]]] = {j: [] for j in job_ids}
    for j, g in s0["jobs"].items():
        job_samples[j].append((g.updated_unix_ms, g.progress.env_steps))
    rss_samples = [status_kib(server.proc.pid, "VmRSS") or 0]
    min_connected = metric(s0["metrics"], "stirl_workers_connected") or 0.0
    end = s0["mono"] + args.seconds
    while (now := time.monotonic()) < end:
        time.sleep(min(1.0, end - now))
        check_alive(server, state.workers)
        rss_samples.append(status_kib(server.proc.pid, "VmRSS") or 0)
        for j in job_ids:
            g = server.stub.GetJob(jobs_pb2.GetJobRequest(id=j))
            job_samples[j].append((g.updated_unix_ms, g.progress.env_steps))
        min_connected = min(min_connected, metric(server.metrics(), "stirl_workers_connected") or 0.0)
    s1 = snapshot()
    for j, g in s1["jobs"].items():
        job_samples[j].append((g.updated_unix_ms, g.progress.env_steps))
    wall = s1["mono"] - s0["mono"]
    rss_samples.append(status_kib(server.proc.pid, "VmRSS") or 0)
    hwm = status_kib(server.proc.pid, "VmHWM")
    worker_rss = sum(v for p in state.workers if (v := status_kib(p.pid, "VmRSS")) is not None)
    worker_pss = sum(v for p in state.workers if (v := pss_kib(p.pid)) is not None)
    workers_alive = sum(p.poll() is None for p in state.workers)

    # ---- throughput per job: first and last distinct publish within the window
    per_job = {}
    for j in job_ids:
        pts = sorted(set(job_samples[j]))
        (ms0, st0), (ms1, st1) = pts[0], pts[-1]
        dt = (ms1 - ms0) / 1000
        per_job[j] = {
            "env_steps": st1 - st0,
            "seconds": dt,
            "steps_per_s": (st1 - st0) / dt if dt > 0 else 0.0,
            "workers_at_start": s0["jobs"][j].progress.workers,
            "workers_at_end": s1["jobs"][j].progress.workers,
        }
    total_rate = sum(v["steps_per_s"] for v in per_job.values())
    prom = {j: (metric(s1["metrics"], f'stirl_env_steps_total{{job="{j}"}}') or 0) - (metric(s0["metrics"], f'stirl_env_steps_total{{job="{j}"}}') or 0) for j in job_ids}
    prom_rate = sum(prom.values()) / wall
    rejected_srv = metric_sum(s1["metrics"], "stirl_batches_rejected_total") - metric_sum(s0["metrics"], "stirl_batches_rejected_total")

    # ---- per worker, from their logs
    for s, a, b in zip(stats, s0["offsets"], s1["offsets"]):
        for line in log_slice(s.log, 0, a):
            if m := COLLECT.search(line):
                s.task_job[m.group(1)] = s.job = m.group(2)
        for line in log_slice(s.log, a, b):
            if m := SENT.search(line):
                n = int(m.group(2))
                s.sent_steps += n
                s.sent_msgs += int(m.group(3))
                s.steps_by_job[s.task_job.get(m.group(1), "?")] += n
            elif REJECTED.search(line):
                s.rejected += 1
            elif RECONNECT.search(line):
                s.reconnects += 1
            elif REPLACED.search(line):
                s.moves += 1
            elif m := COLLECT.search(line):
                s.task_job[m.group(1)] = s.job = m.group(2)
    steps = [s.sent_steps / wall for s in stats]
    idle = [s.worker_id for s in stats if s.sent_steps == 0]
    by_job = {j: [s.sent_steps / wall for s in stats if s.job == j and s.moves == 0] for j in job_ids}
    job_rates = [v["steps_per_s"] for v in per_job.values()]
    for j in job_ids:
        per_job[j]["worker_log_steps_per_s"] = sum(s.steps_by_job[j] for s in stats) / wall

    busy0, tot0 = s0["machine"]
    busy1, tot1 = s1["machine"]
    server_log = server.log.read_text(errors="replace")
    warn_lines = [l for l in server_log.splitlines() if " WARN " in l or " ERROR " in l]
    # Distinct messages, with the timestamp dropped and ids and numbers folded together.
    kinds = Counter(re.sub(r"\d+", "N", re.sub(r"j-[0-9a-f]+", "j-X", l.split(" ", 1)[-1].strip())) for l in warn_lines)

    return {
        "date": time.strftime("%Y-%m-%d %H:%M:%S %Z"),
        "machine": machine_line(),
        "loadavg_before": load_before,
        "loadavg_end": os.getloadavg(),
        "server_binary": binary("stirl-server"),
        "env": args.env,
        "workers": args.workers,
        "jobs": args.jobs,
        "batch_steps": args.batch_steps,
        "settle_timeout": args.settle_timeout,
        "learner": learner_note(args),
        "connect_seconds": round(t_connected, 1),
        "balanced_after_seconds": None if balanced_after is None else round(balanced_after, 1),
        "workers_per_job_before_window": split,
        "window_seconds": round(wall, 2),
        "workers_connected_min": min_connected,
        "workers_alive_end": workers_alive,
        "throughput": {
            "steps_per_s": total_rate,
            "steps_per_s_prometheus": prom_rate,
            "batches_per_s": total_rate / args.batch_steps,
            "per_job": per_job,
        },
        "fairness": {
            "workers_jain": jain(steps),
            "workers_min_max": min_max(steps),
            "worker_steps_per_s": {"min": min(steps), "median": sorted(steps)[len(steps) // 2], "max": max(steps), "mean": sum(steps) / len(steps)},
            "workers_idle": idle,
            "workers_moved_in_window": sum(s.moves > 0 for s in stats),
            "workers_per_job_unmoved": {j: len(v) for j, v in by_job.items()},
            "workers_jain_within_job": {j: jain(v) if v else None for j, v in by_job.items()},
            "jobs_jain": jain(job_rates),
            "jobs_min_max": min_max(job_rates),
            "worker_sent_sum_per_s": sum(steps),
            "worker_rejected": sum(s.rejected for s in stats),
            "worker_reconnects": sum(s.reconnects for s in stats),
        },
        "server": {
            "cpu_cores": (s1["server_cpu"] - s0["server_cpu"]) / wall,
            "rss_mib_peak_window": max(rss_samples) / 1024,
            "rss_mib_final": rss_samples[-1] / 1024,
            "hwm_mib": (hwm or 0) / 1024,
            "batches_rejected": rejected_srv,
            "log_warnings": len(warn_lines),
            "log_warning_kinds": [{"count": n, "message": m} for m, n in kinds.most_common(8)],
        },
        "workers_total": {
            "cpu_cores": (s1["worker_cpu"] - s0["worker_cpu"]) / wall,
            "rss_mib": worker_rss / 1024,
            "pss_mib": worker_pss / 1024,
        },
        "machine_cpu_busy_cores": (busy1 - busy0) / (tot1 - tot0) * (os.cpu_count() or 1) if tot1 > tot0 else None,
    }


def check_alive(server: Server, workers: list[subprocess.Popen]) -> None:
    if server.proc.poll() is not None:
        raise RuntimeError(f"stirl-server exited with {server.proc.returncode}:\n{server.log.read_text(errors='replace')[-3000:]}")
    dead = [p for p in workers if p.poll() is not None]
    if dead:
        raise RuntimeError(f"{len(dead)} worker(s) exited, e.g. pid {dead[0].pid} with {dead[0].returncode}")


def machine_line() -> str:
    cpu = next((l.split(":", 1)[1].strip() for l in Path("/proc/cpuinfo").read_text().splitlines() if l.startswith("model name")), platform.processor())
    mem = status_mem_total()
    return f'{os.cpu_count()} vCPU "{cpu}", {mem:.0f} GiB'


def status_mem_total() -> float:
    for line in Path("/proc/meminfo").read_text().splitlines():
        if line.startswith("MemTotal:"):
            return int(line.split()[1]) / 1024 / 1024
    return float("nan")


def report(r: dict) -> None:
    t, f, s, w = r["throughput"], r["fairness"], r["server"], r["workers_total"]
    ws = f["worker_steps_per_s"]
    rows = [
        ("date", r["date"]),
        ("machine", f"{r['machine']}; loadavg (1 min) before start {r['loadavg_before'][0]:.2f}, at end {r['loadavg_end'][0]:.2f}"),
        ("server binary", r["server_binary"]),
        ("setup", f"{r['workers']} workers (--max-envs 1), {r['jobs']} rl jobs on {r['env']}, batch_steps {r['batch_steps']}"),
        ("learner", r["learner"]),
        ("connect", f"all workers connected after {r['connect_seconds']} s; min connected in window {f_int(r['workers_connected_min'])}, alive at end {r['workers_alive_end']}"),
        (
            "spread",
            (
                f"workers per job within 1 of each other {r['balanced_after_seconds']} s after submitting"
                if r["balanced_after_seconds"] is not None
                else f"NOT balanced {r['settle_timeout']:g} s after submitting: {r['workers_per_job_before_window']} workers per job"
            ),
        ),
        ("window", f"{r['window_seconds']:.1f} s"),
        ("throughput", f"{t['steps_per_s']:,.0f} env steps/s accepted ({t['batches_per_s']:,.1f} batches/s); /metrics counter: {t['steps_per_s_prometheus']:,.0f}"),
    ]
    for j, v in t["per_job"].items():
        rows.append((f"  job {j}", (f"{v['steps_per_s']:,.0f} steps/s (workers' logs {v['worker_log_steps_per_s']:,.0f}), workers {v['workers_at_start']} at start, {v['workers_at_end']} at end")))
    rows += [
        ("fairness, jobs", f"Jain {f['jobs_jain']:.3f}, min/max {f['jobs_min_max']:.3f}"),
        ("fairness, workers", (f"Jain {f['workers_jain']:.3f}, min/max {f['workers_min_max']:.3f} (steps/s min {ws['min']:.0f}, median {ws['median']:.0f}, max {ws['max']:.0f})")),
        (
            "  within each job",
            ", ".join(f"{j}: Jain {v:.3f} over {f['workers_per_job_unmoved'][j]}" if v is not None else f"{j}: none" for j, v in f["workers_jain_within_job"].items())
            + f" (workers that stayed on it; {f['workers_moved_in_window']} moved between jobs in the window)",
        ),
        ("  idle workers", f"{len(f['workers_idle'])}" + (f" ({', '.join(f['workers_idle'][:8])}{' ...' if len(f['workers_idle']) > 8 else ''})" if f["workers_idle"] else "")),
        ("  check", f"workers' logs: {f['worker_sent_sum_per_s']:,.0f} steps/s sent; {f['worker_rejected']} rejected, {f['worker_reconnects']} reconnects"),
        ("server CPU", f"{s['cpu_cores']:.2f} cores"),
        ("server RSS", f"peak in window {s['rss_mib_peak_window']:.1f} MiB, final {s['rss_mib_final']:.1f} MiB, VmHWM {s['hwm_mib']:.1f} MiB"),
        ("server log", f"{s['log_warnings']} WARN/ERROR lines; {s['batches_rejected']:.0f} batches rejected"),
        ("workers (all)", f"CPU {w['cpu_cores']:.2f} cores, RSS {w['rss_mib']:,.0f} MiB (PSS {w['pss_mib']:,.0f} MiB)"),
        ("machine CPU busy", f"{r['machine_cpu_busy_cores']:.2f} cores" if r["machine_cpu_busy_cores"] is not None else "-"),
    ]
    width = max(len(k) for k, _ in rows)
    print()
    for k, v in rows:
        print(f"{k:<{width}}  {v}")
    for k in s["log_warning_kinds"]:
        print(f"  server log x{k['count']}: {k['message'][:180]}")


def f_int(x: float) -> str:
    return f"{x:.0f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--workers", type=int, default=64, help="worker processes (default 64)")
    ap.add_argument("--jobs", type=int, default=2, help="concurrent rl jobs (default 2)")
    ap.add_argument("--seconds", type=float, default=60, help="measurement window in seconds (default 60)")
    ap.add_argument("--warmup", type=float, default=5, help="seconds between steady state and the window (default 5)")
    ap.add_argument("--env", default="Pendulum-v1", help="env id (default Pendulum-v1)")
    ap.add_argument("--batch-steps", type=int, default=200, help="rollout.batch_steps (default 200, the spec default)")
    ap.add_argument("--utd", type=float, default=0.0, help="turn learning on with this update_to_data (default: off)")
    ap.add_argument("--connect-timeout", type=float, default=300, help="seconds for all workers to connect (default 300)")
    ap.add_argument("--settle-timeout", type=float, default=120, help="seconds to wait after submitting for the workers to spread evenly over the jobs (default 120)")
    ap.add_argument("--json", type=Path, help="also write the result as JSON here")
    ap.add_argument("--keep", action="store_true", help="keep the temp dir (server and worker logs)")
    args = ap.parse_args()
    if args.workers < 1 or args.jobs < 1 or args.seconds <= 0:
        ap.error("--workers and --jobs must be at least 1, --seconds positive")

    signal.signal(signal.SIGTERM, _raise_interrupt)
    signal.signal(signal.SIGHUP, _raise_interrupt)
    tmp = Path(tempfile.mkdtemp(prefix="stirl-load-"))
    state = Run()
    ok = False
    try:
        result = run(args, tmp, state)
        ok = True
    except KeyboardInterrupt:
        print("\ninterrupted; stopping the workers and the server", file=sys.stderr)
    except Exception as e:  # noqa: BLE001  (reported, then cleaned up)
        print(f"error: {e}", file=sys.stderr)
    finally:
        # Ignore further Ctrl-C while stopping: a half-done cleanup would leave orphans.
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        stop_group(state.workers, grace=10)
        state.cancel_jobs()  # after the workers: no batch in flight gets refused
        if state.server is not None:
            stop_group([state.server.proc], grace=15)
        if args.keep or not ok:
            print(f"logs kept in {tmp}", file=sys.stderr)
        else:
            shutil.rmtree(tmp, ignore_errors=True)
    if not ok:
        sys.exit(1)
    report(result)
    if args.json:
        args.json.write_text(json.dumps(result, indent=2) + "\n")
        print(f"\nwrote {args.json}")


if __name__ == "__main__":
    main()
