import numpy as np
import pytest

from stirl_worker.encoding import (
    EncodingError,
    RawBatch,
    decode_batch,
    encode_batch,
    message_limit,
    row_bytes,
)
from stirl_worker.proto.stirl.v1 import worker_pb2 as pb


def random_batch(n=100, obs_dim=4, act_dim=2, seed=0) -> RawBatch:
    rng = np.random.default_rng(seed)
    return RawBatch(
        obs=rng.standard_normal((n, obs_dim)).astype(np.float32),
        actions=rng.uniform(-1, 1, (n, act_dim)).astype(np.float32),
        rewards=rng.standard_normal(n).astype(np.float32),
        next_obs=rng.standard_normal((n, obs_dim)).astype(np.float32),
        terminated=rng.random(n) < 0.1,
        episodes=[(9, 1.5, 10), (50, -2.0, 41), (99, 3.25, 49)],
    )


def test_round_trip_one_message():
    batch = random_batch()
    (msg,) = encode_batch(
        batch, task_id=3, job_id="job-a", policy_version=7, first_seq=5, max_bytes=message_limit(0)
    )
    assert (msg.task_id, msg.job_id, msg.policy_version, msg.seq) == (3, "job-a", 7, 5)
    assert (msg.n, msg.obs_dim, msg.act_dim) == (100, 4, 2)
    assert len(msg.obs) == 100 * 4 * 4 and len(msg.terminated) == 100
    # decode by hand with numpy, as the server does
    np.testing.assert_array_equal(np.frombuffer(msg.obs, "<f4").reshape(100, 4), batch.obs)
    np.testing.assert_array_equal(np.frombuffer(msg.actions, "<f4").reshape(100, 2), batch.actions)
    np.testing.assert_array_equal(np.frombuffer(msg.rewards, "<f4"), batch.rewards)
    np.testing.assert_array_equal(
        np.frombuffer(msg.next_obs, "<f4").reshape(100, 4), batch.next_obs
    )
    np.testing.assert_array_equal(
        np.frombuffer(msg.terminated, np.uint8), batch.terminated.astype(np.uint8)
    )
    assert list(msg.episode_returns) == [1.5, -2.0, 3.25]
    assert list(msg.episode_lengths) == [10, 41, 49]
    decoded = decode_batch(msg)
    np.testing.assert_array_equal(decoded.next_obs, batch.next_obs)


def test_split_under_small_limit():
    batch = random_batch(n=100)
    limit = 1200
    msgs = encode_batch(
        batch, task_id=1, job_id="j", policy_version=2, first_seq=10, max_bytes=limit
    )
    assert len(msgs) > 1
    assert [m.seq for m in msgs] == list(range(10, 10 + len(msgs)))
    assert all(pb.WorkerMessage(batch=m).ByteSize() <= limit for m in msgs)
    assert sum(m.n for m in msgs) == 100
    decoded = [decode_batch(m) for m in msgs]
    np.testing.assert_array_equal(np.concatenate([d.obs for d in decoded]), batch.obs)
    np.testing.assert_array_equal(np.concatenate([d.terminated for d in decoded]), batch.terminated)
    # each episode goes with the message holding the row where it ended
    rows = np.cumsum([0] + [m.n for m in msgs])
    for row, ret, length in batch.episodes:
        k = int(np.searchsorted(rows, row, side="right")) - 1
        assert ret in list(msgs[k].episode_returns)
        assert length in list(msgs[k].episode_lengths)
    assert sum(len(m.episode_returns) for m in msgs) == 3


def test_limits():
    assert message_limit(0) == 4 * 1024 * 1024
    assert message_limit(16 * 1024 * 1024) == 4 * 1024 * 1024
    assert message_limit(65536) == 65536
    with pytest.raises(EncodingError, match="does not fit"):
        encode_batch(
            random_batch(n=3, obs_dim=100),
            task_id=1,
            job_id="j",
            policy_version=0,
            first_seq=0,
            max_bytes=row_bytes(100, 2),
        )
