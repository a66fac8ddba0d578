"""Benchmark (b): env steps/s through 1 and 2 stirl workers against a plain
Gymnasium loop in one process, all measured in this run on this machine.

Both sides take uniform random actions (a job in its random-exploration phase),
so the comparison isolates what stirl adds: the worker loop, batch encoding,
gRPC transport and the server's validation and accounting.

    .venv/bin/python bench/workers.py [--steps 20000] [--env Hopper-v5]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import grpc
import gymnasium as gym
import numpy as np
from stirl.v1 import jobs_pb2, jobs_pb2_grpc

ROOT = Path(__file__).resolve().parent.parent


def plain_loop(env_id: str, steps: int) -> float:
    env = gym.make(env_id)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    low, high = env.action_space.low, env.action_space.high
    start = time.perf_counter()
    for _ in range(steps):
        a = low + (rng.uniform(-1, 1, size=low.shape) + 1) / 2 * (high - low)
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
    return steps / (time.perf_counter() - start)


def binary(name: str) -> str:
    for profile in ("release", "debug"):
        p = ROOT / "target" / profile / name
        if p.exists():
            return str(p)
    sys.exit(f"{name} not built: run scripts/setup.sh (or cargo build --release)")


def through_workers(env_id: str, steps: int, n_workers: int) -> float:
    with tempfile.TemporaryDirectory() as tmp:
        ready = Path(tmp) / "ready.json"
        server = subprocess.Popen(
            [binary("stirl-server"), "--listen", "127.0.0.1:0", "--metrics-listen", "off", "--data-dir", tmp, "--ready-file", str(ready)],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        workers = []
        try:
            while not ready.exists():
                time.sleep(0.05)
            addr = json.loads(ready.read_text())["grpc"]
            venv_bin = Path(sys.executable).parent
            workers = [
                subprocess.Popen([str(venv_bin / "stirl-worker"), "--server", addr, "--worker-id", f"bench-{i}"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL) for i in range(n_workers)
            ]
            stub = jobs_pb2_grpc.JobServiceStub(grpc.insecure_channel(addr))
            time.sleep(3)  # let the workers import MuJoCo and connect
            total = steps * n_workers
            spec = jobs_pb2.JobSpec(
                kind="rl",
                env=env_id,
                seed=0,
                total_env_steps=total,
                # Random exploration for the whole budget: no learner in the way.
                sac=jobs_pb2.SacSpec(learning_starts=total - 1, hidden=[32]),
                rollout=jobs_pb2.RolloutSpec(batch_steps=1000, envs_per_worker=1),
                eval=jobs_pb2.EvalSpec(every_steps=10 * total, episodes=1),
            )
            job = stub.SubmitJob(jobs_pb2.SubmitJobRequest(spec=spec)).job
            samples = []
            while True:
                j = stub.GetJob(jobs_pb2.GetJobRequest(id=job.id))
                samples.append((time.perf_counter(), j.progress.env_steps))
                if j.progress.env_steps >= total or j.state >= jobs_pb2.JOB_STATE_SUCCEEDED:
                    break
                time.sleep(0.1)
            # Rate between 10 % and 90 % of the budget: start-up and the tail excluded.
            lo = next(s for s in samples if s[1] >= 0.1 * total)
            hi = next(s for s in samples if s[1] >= 0.9 * total)
            return (hi[1] - lo[1]) / (hi[0] - lo[0])
        finally:
            for w in workers:
                w.send_signal(signal.SIGTERM)
            server.send_signal(signal.SIGTERM)
            for p in [*workers, server]:
                p.wait(20)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--env", default="Hopper-v5")
    ap.add_argument("--steps", type=int, default=20_000, help="env steps per worker (and for the plain loop)")
    args = ap.parse_args()
    cpu = next((l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo") if l.startswith("model name")), platform.processor())
    print(f"machine: {os.cpu_count()} cores, {cpu}")
    plain = plain_loop(args.env, args.steps)
    print(f"plain gymnasium loop ({args.env}, 1 process): {plain:.0f} steps/s")
    for n in (1, 2):
        rate = through_workers(args.env, args.steps, n)
        print(f"stirl {n} worker{'s' if n > 1 else ''}: {rate:.0f} steps/s  ratio vs plain = {rate / plain:.2f}")


if __name__ == "__main__":
    main()
