import uuid

import numpy as np
import pytest

from fake_server import FakeServer
from helpers import actor_weights, collect_assign, start_worker
from stirl_worker.proto.stirl.v1 import worker_pb2 as pb


@pytest.fixture
def server():
    s = FakeServer()
    yield s
    s.stop()


def welcome(server: FakeServer) -> pb.Hello:
    hello = server.expect("hello")
    server.send(
        welcome=pb.Welcome(heartbeat_ms=100, lease_ms=1000, max_message_bytes=8 * 1024 * 1024)
    )
    return hello


def test_session_collect_eval_stop(server):
    worker, thread, result = start_worker(server.address)
    hello = welcome(server)
    assert hello.worker_id == "test-worker"
    assert hello.protocol_version == 1 and hello.max_envs == 2
    assert str(uuid.UUID(hello.incarnation)) == hello.incarnation
    assert "InvertedPendulum-v5" in hello.env_ids and list(hello.env_ids) == sorted(hello.env_ids)
    server.expect("heartbeat", timeout=2)

    server.send(
        assign=pb.Assign(
            task_id=7,
            job_id="job-1",
            kind=pb.TASK_KIND_COLLECT,
            env_id="InvertedPendulum-v5",
            seed=3,
            num_envs=4,
            batch_steps=64,
        )
    )
    server.send(
        policy=pb.PolicyUpdate(
            job_id="job-1", version=1, weights=actor_weights(4, 1, hidden=(16, 16))
        )
    )
    server.send(credits=pb.Credits(task_id=99, batches=5))  # not the current task: ignored
    server.send(credits=pb.Credits(task_id=7, batches=2))
    for seq in (0, 1):
        batch = server.expect("batch")
        assert (batch.task_id, batch.job_id, batch.seq, batch.policy_version) == (
            7,
            "job-1",
            seq,
            1,
        )
        assert (batch.n, batch.obs_dim, batch.act_dim) == (64, 4, 1)
        assert len(batch.obs) == len(batch.next_obs) == 64 * 4 * 4
        assert len(batch.actions) == len(batch.rewards) == 64 * 4
        assert len(batch.terminated) == 64
        actions = np.frombuffer(batch.actions, "<f4")
        assert np.all(np.abs(actions) <= 1.0)
        assert len(batch.episode_returns) == len(batch.episode_lengths)

    server.send(
        assign=pb.Assign(
            task_id=8,
            job_id="job-1",
            kind=pb.TASK_KIND_EVAL,
            env_id="InvertedPendulum-v5",
            seed=50,
            episodes=3,
            policy_version=1,
        )
    )
    result_msg = server.expect("eval_result")
    assert (result_msg.task_id, result_msg.job_id, result_msg.policy_version) == (8, "job-1", 1)
    assert len(result_msg.returns) == len(result_msg.lengths) == 3
    assert list(result_msg.successes) == []

    server.send(assign=pb.Assign(task_id=9, kind=pb.TASK_KIND_DESCRIBE, env_id="Nope-v0"))
    failed = server.expect("task_failed")
    assert failed.task_id == 9 and "Nope-v0" in failed.error
    server.send(
        assign=pb.Assign(task_id=10, kind=pb.TASK_KIND_DESCRIBE, env_id="InvertedPendulum-v5")
    )
    desc = server.expect("env_description")
    assert (desc.task_id, desc.obs_dim, desc.act_dim) == (10, 4, 1)

    server.send(rejected=pb.Rejected(task_id=7, reason="just testing"))
    server.send(stop=pb.Stop(reason="test over"))
    thread.join(5)
    assert not thread.is_alive() and result == [0]


def test_eval_waits_for_its_policy_version(server):
    worker, thread, result = start_worker(server.address)
    welcome(server)
    server.send(
        assign=pb.Assign(
            task_id=1,
            job_id="j",
            kind=pb.TASK_KIND_EVAL,
            env_id="InvertedPendulum-v5",
            seed=0,
            episodes=1,
            policy_version=2,
        )
    )
    server.send(policy=pb.PolicyUpdate(job_id="j", version=3, weights=actor_weights(4, 1)))
    assert server.expect("eval_result").policy_version == 3  # the latest >= 2
    server.send(stop=pb.Stop())
    thread.join(5)
    assert result == [0]


def test_reconnects_with_same_incarnation_and_drops_tasks(server):
    worker, thread, result = start_worker(server.address)
    first = welcome(server)
    server.send(
        assign=pb.Assign(
            task_id=7,
            job_id="j",
            kind=pb.TASK_KIND_COLLECT,
            env_id="InvertedPendulum-v5",
            num_envs=1,
            batch_steps=8,
        )
    )
    server.end_stream()
    server.expect("closed")
    second = welcome(server)
    assert second.incarnation == first.incarnation
    server.send(credits=pb.Credits(task_id=7, batches=1))  # task 7 was dropped
    server.assert_quiet(0.5)
    worker.request_shutdown()
    thread.join(3)
    assert result == [0]


def test_gives_up_after_disconnect():
    worker, thread, result = start_worker("127.0.0.1:1", exit_after_disconnect_s=0.5)
    thread.join(5)
    assert result == [1]


def test_small_server_limit_splits_each_credit(server):
    worker, thread, result = start_worker(server.address)
    server.expect("hello")
    server.send(welcome=pb.Welcome(heartbeat_ms=100, lease_ms=1000, max_message_bytes=2048))
    assign = collect_assign(task_id=3, job_id="j", env_id="Hopper-v5", seed=1, batch_steps=40)
    server.send(assign=assign)
    server.send(credits=pb.Credits(task_id=3, batches=2))
    batches = []
    while sum(b.n for b in batches) < 80:
        batches.append(server.expect("batch"))
    assert [b.seq for b in batches] == list(range(len(batches)))
    assert len(batches) > 2  # 40 Hopper rows (~105 bytes each) do not fit 2048 bytes
    assert all(pb.WorkerMessage(batch=b).ByteSize() <= 2048 for b in batches)
    assert all(b.obs_dim == 11 and b.act_dim == 3 and b.policy_version == 0 for b in batches)
    server.assert_quiet(0.3)  # exactly two credits' worth
    worker.request_shutdown()
    thread.join(3)
    assert result == [0]
