"""Collected transitions -> TransitionBatch messages, split to fit the message-size limit;
fixed-horizon episodes -> Trajectory messages (never split).

Each TransitionBatch carries `n` whole transitions (rows) and the episodes that ended on one
of its rows. One credit is one logical batch of `batch_steps` transitions; when that does not
fit one message it is sent as several messages with consecutive `seq` numbers.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from stirl_worker.proto.stirl.v1 import worker_pb2

MiB = 1024 * 1024
# Channel limits (both directions) and the cap on one TransitionBatch.
CHANNEL_MAX_MESSAGE_BYTES = 8 * MiB
BATCH_MAX_MESSAGE_BYTES = 4 * MiB
# Room for the scalar fields, job id and field tags of one message, on top of the rows.
_FIXED_OVERHEAD = 128
# The TransitionBatch travels inside a WorkerMessage: one tag byte plus a length varint.
WRAPPER_OVERHEAD = 6


class EncodingError(ValueError):
    pass


@dataclass
class RawBatch:
    """Transitions in row order; obs/next_obs [n, obs_dim], actions [n, act_dim] in [-1, 1]."""

    obs: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    next_obs: np.ndarray
    terminated: np.ndarray  # bool [n]
    # (row index where the episode ended, true return, length)
    episodes: list[tuple[int, float, int]] = field(default_factory=list)

    @property
    def n(self) -> int:
        return int(self.rewards.shape[0])


def message_limit(server_max_bytes: int) -> int:
    """min(4 MiB, the server's limit); a server limit of 0 means "not stated"."""
    if server_max_bytes <= 0:
        return BATCH_MAX_MESSAGE_BYTES
    return min(BATCH_MAX_MESSAGE_BYTES, server_max_bytes)


def trajectory_limit(server_max_bytes: int) -> int:
    """Largest Trajectory message: the server's limit, capped at the channel's (8 MiB, also
    what is used when the server states none)."""
    if server_max_bytes <= 0:
        return CHANNEL_MAX_MESSAGE_BYTES
    return min(CHANNEL_MAX_MESSAGE_BYTES, server_max_bytes)


def row_bytes(obs_dim: int, act_dim: int) -> int:
    return 4 * (2 * obs_dim + act_dim + 1) + 1


def f32(x: np.ndarray) -> bytes:
    return np.ascontiguousarray(x, dtype="<f4").tobytes()


def _message(
    batch: RawBatch, lo: int, hi: int, *, task_id: int, job_id: str, policy_version: int, seq: int
) -> worker_pb2.TransitionBatch:
    eps = [(r, ln) for row, r, ln in batch.episodes if lo <= row < hi]
    return worker_pb2.TransitionBatch(
        task_id=task_id,
        job_id=job_id,
        policy_version=policy_version,
        seq=seq,
        n=hi - lo,
        obs_dim=batch.obs.shape[1],
        act_dim=batch.actions.shape[1],
        obs=f32(batch.obs[lo:hi]),
        actions=f32(batch.actions[lo:hi]),
        rewards=f32(batch.rewards[lo:hi]),
        next_obs=f32(batch.next_obs[lo:hi]),
        terminated=np.asarray(batch.terminated[lo:hi], dtype=np.uint8).tobytes(),
        episode_returns=[r for r, _ in eps],
        episode_lengths=[ln for _, ln in eps],
    )


def encode_batch(
    batch: RawBatch,
    *,
    task_id: int,
    job_id: str,
    policy_version: int,
    first_seq: int,
    max_bytes: int,
) -> list[worker_pb2.TransitionBatch]:
    """Splits `batch` into as few equal-row messages as fit in `max_bytes` each, counting
    the WorkerMessage wrapper around each TransitionBatch."""
    n = batch.n
    per_row = row_bytes(batch.obs.shape[1], batch.actions.shape[1])
    overhead = _FIXED_OVERHEAD + len(job_id.encode()) + 15 * len(batch.episodes)
    rows = max(1, (max_bytes - overhead) // per_row)
    while True:
        msgs = []
        for k, lo in enumerate(range(0, max(n, 1), rows)):
            msgs.append(
                _message(
                    batch,
                    lo,
                    min(n, lo + rows),
                    task_id=task_id,
                    job_id=job_id,
                    policy_version=policy_version,
                    seq=first_seq + k,
                )
            )
        if all(m.ByteSize() + WRAPPER_OVERHEAD <= max_bytes for m in msgs):
            return msgs
        if rows == 1:
            raise EncodingError(
                f"one transition ({per_row} bytes of data) does not fit the "
                f"{max_bytes}-byte message limit"
            )
        rows = max(1, rows // 2)


def decode_batch(msg: worker_pb2.TransitionBatch) -> RawBatch:
    """The inverse of encode_batch for one message (rows as float32).

    Episode end rows are not on the wire; they come back as -1.
    """
    n, od, ad = msg.n, msg.obs_dim, msg.act_dim
    return RawBatch(
        obs=np.frombuffer(msg.obs, dtype="<f4").reshape(n, od),
        actions=np.frombuffer(msg.actions, dtype="<f4").reshape(n, ad),
        rewards=np.frombuffer(msg.rewards, dtype="<f4").reshape(n),
        next_obs=np.frombuffer(msg.next_obs, dtype="<f4").reshape(n, od),
        terminated=np.frombuffer(msg.terminated, dtype=np.uint8).astype(bool),
        episodes=[
            (-1, r, ln) for r, ln in zip(msg.episode_returns, msg.episode_lengths, strict=True)
        ],
    )


@dataclass
class RawTrajectory:
    """One fixed-horizon episode of T steps: obs [T + 1, obs_dim] (s_0 .. s_T), actions
    [T, act_dim] in [-1, 1], rewards [T], terminated bool [T]; `length` real steps."""

    obs: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    terminated: np.ndarray
    length: int
    episode_return: float
    success: bool | None = None

    @property
    def steps(self) -> int:
        return int(self.rewards.shape[0])


def encode_trajectory(
    traj: RawTrajectory, *, task_id: int, job_id: str, policy_version: int, episode: int
) -> worker_pb2.Trajectory:
    msg = worker_pb2.Trajectory(
        task_id=task_id,
        job_id=job_id,
        policy_version=policy_version,
        episode=episode,
        obs_dim=traj.obs.shape[1],
        act_dim=traj.actions.shape[1],
        steps=traj.steps,
        obs=f32(traj.obs),
        actions=f32(traj.actions),
        rewards=f32(traj.rewards),
        terminated=np.asarray(traj.terminated, dtype=np.uint8).tobytes(),
        length=traj.length,
        episode_return=traj.episode_return,
    )
    if traj.success is not None:
        msg.success = traj.success
    return msg


def trajectory_message_bytes(
    steps: int,
    obs_dim: int,
    act_dim: int,
    *,
    task_id: int,
    job_id: str,
    policy_version: int,
    episode: int,
) -> int:
    """Upper bound on the wire size of one such Trajectory inside its WorkerMessage (every
    optional field present, length = steps, a nonzero return)."""
    probe = RawTrajectory(
        obs=np.zeros((steps + 1, obs_dim), np.float32),
        actions=np.zeros((steps, act_dim), np.float32),
        rewards=np.zeros(steps, np.float32),
        terminated=np.zeros(steps, bool),
        length=steps,
        episode_return=1.0,
        success=True,
    )
    msg = encode_trajectory(
        probe, task_id=task_id, job_id=job_id, policy_version=policy_version, episode=episode
    )
    return worker_pb2.WorkerMessage(trajectory=msg).ByteSize()


def decode_trajectory(msg: worker_pb2.Trajectory) -> RawTrajectory:
    """The inverse of encode_trajectory (arrays as float32)."""
    t, od, ad = msg.steps, msg.obs_dim, msg.act_dim
    return RawTrajectory(
        obs=np.frombuffer(msg.obs, dtype="<f4").reshape(t + 1, od),
        actions=np.frombuffer(msg.actions, dtype="<f4").reshape(t, ad),
        rewards=np.frombuffer(msg.rewards, dtype="<f4").reshape(t),
        terminated=np.frombuffer(msg.terminated, dtype=np.uint8).reshape(t).astype(bool),
        length=msg.length,
        episode_return=msg.episode_return,
        success=msg.success if msg.HasField("success") else None,
    )
