"""Shared test helpers: safetensors actor weights, COLLECT assignments."""

from __future__ import annotations

import threading

import numpy as np
from safetensors.numpy import save

from stirl_worker.proto.stirl.v1 import worker_pb2


def actor_tensors(
    obs_dim: int,
    act_dim: int,
    hidden=(8,),
    seed: int = 0,
    scale: float = 0.3,
    log_std_bias: float = -1.0,
) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    tensors = {}
    size = obs_dim
    for k, h in enumerate(hidden, start=1):
        tensors[f"fc{k}.weight"] = (rng.standard_normal((h, size)) * scale).astype(np.float32)
        tensors[f"fc{k}.bias"] = (rng.standard_normal(h) * scale).astype(np.float32)
        size = h
    tensors["mu.weight"] = (rng.standard_normal((act_dim, size)) * scale).astype(np.float32)
    tensors["mu.bias"] = np.zeros(act_dim, np.float32)
    tensors["log_std.weight"] = np.zeros((act_dim, size), np.float32)
    tensors["log_std.bias"] = np.full(act_dim, log_std_bias, np.float32)
    return tensors


def actor_weights(*args, metadata=None, **kwargs) -> bytes:
    return save(actor_tensors(*args, **kwargs), metadata=metadata)


def start_worker(address: str, worker_id: str = "test-worker", max_envs: int = 2, **kw):
    """A Worker on `address` running in a daemon thread: (worker, thread, [exit code])."""
    from stirl_worker.worker import Worker, WorkerConfig

    cfg = WorkerConfig(
        server=address, worker_id=worker_id, max_envs=max_envs, backoff_initial_s=0.05, **kw
    )
    worker = Worker(cfg)
    result = []
    thread = threading.Thread(target=lambda: result.append(worker.run()), daemon=True)
    thread.start()
    return worker, thread, result


def collect_assign(**kw) -> worker_pb2.Assign:
    """A COLLECT assignment on InvertedPendulum-v5; keywords override its fields."""
    base = dict(
        task_id=1,
        job_id="job",
        kind=worker_pb2.TASK_KIND_COLLECT,
        env_id="InvertedPendulum-v5",
        seed=11,
        num_envs=2,
        batch_steps=23,
    )
    base.update(kw)
    return worker_pb2.Assign(**base)
