"""TRAJECTORIES (and fixed-horizon COLLECT) through a real session with the fake server."""

import threading

import numpy as np
import pytest

from fake_server import FakeServer
from helpers import actor_weights
from stirl_worker.encoding import decode_batch, decode_trajectory
from stirl_worker.proto.stirl.v1 import worker_pb2 as pb
from stirl_worker.worker import Worker, WorkerConfig

PENDULUM = "InvertedPendulum-v5"


@pytest.fixture
def server():
    s = FakeServer()
    yield s
    s.stop()


def connect(server: FakeServer, max_message_bytes=8 * 1024 * 1024, **kw):
    cfg = WorkerConfig(
        server=server.address, worker_id="traj-worker", max_envs=2, backoff_initial_s=0.05, **kw
    )
    worker = Worker(cfg)
    result = []
    thread = threading.Thread(target=lambda: result.append(worker.run()), daemon=True)
    thread.start()
    server.expect("hello")
    server.send(
        welcome=pb.Welcome(heartbeat_ms=100, lease_ms=1000, max_message_bytes=max_message_bytes)
    )
    return thread, result


def stop(server: FakeServer, thread, result) -> None:
    server.send(stop=pb.Stop(reason="test over"))
    thread.join(5)
    assert not thread.is_alive() and result == [0]


def traj(task_id: int, **kw) -> pb.ServerMessage:
    base = dict(
        task_id=task_id,
        job_id="j",
        kind=pb.TASK_KIND_TRAJECTORIES,
        env_id=PENDULUM,
        seed=20,
        episodes=3,
        policy_version=1,
        horizon=50,
    )
    base.update(kw)
    return pb.Assign(**base)


def receive(server: FakeServer, n: int) -> list[pb.Trajectory]:
    return [server.expect("trajectory") for _ in range(n)]


def test_trajectories_task(server):
    thread, result = connect(server)
    server.send(policy=pb.PolicyUpdate(job_id="j", version=1, weights=actor_weights(4, 1, seed=3)))
    server.send(assign=traj(5, deterministic=True))
    first = receive(server, 3)
    assert [m.episode for m in first] == [0, 1, 2]
    for m in first:
        assert (m.task_id, m.job_id, m.policy_version) == (5, "j", 1)
        assert (m.obs_dim, m.act_dim, m.steps) == (4, 1, 50)
        t = decode_trajectory(m)
        assert t.obs.shape == (51, 4) and t.actions.shape == (50, 1) and t.rewards.shape == (50,)
        assert len(m.terminated) == 50 and 1 <= m.length <= 50
        assert np.all(t.terminated[m.length - 1 :] == (m.length < 50))
        assert np.all(t.rewards[m.length :] == 0.0)
        assert m.episode_return == pytest.approx(float(t.rewards.sum()), rel=1e-6)
    # the same task again: the same trajectories, byte for byte
    server.send(assign=traj(6, deterministic=True))
    again = receive(server, 3)
    for a, b in zip(first, again, strict=True):
        assert b.task_id == 6
        b.task_id = a.task_id
        assert a.SerializeToString() == b.SerializeToString()
    stop(server, thread, result)


def test_random_policy_trajectories_and_fifo_with_eval(server):
    thread, result = connect(server)
    # a newer policy is held, but version 0 asks for a random-policy dataset
    server.send(policy=pb.PolicyUpdate(job_id="j", version=2, weights=actor_weights(4, 1)))
    server.send(assign=traj(7, policy_version=0, episodes=2))
    server.send(
        assign=pb.Assign(
            task_id=8,
            job_id="j",
            kind=pb.TASK_KIND_EVAL,
            env_id=PENDULUM,
            seed=1,
            episodes=1,
            policy_version=2,
        )
    )
    server.send(assign=traj(9, policy_version=2, episodes=1))
    random = receive(server, 2)
    assert all(m.task_id == 7 and m.policy_version == 0 for m in random)
    for m in random:
        actions = decode_trajectory(m).actions
        assert np.all(np.abs(actions) <= 1.0) and actions.std() > 0.3
    assert server.expect("eval_result").task_id == 8
    assert server.expect("trajectory").task_id == 9
    stop(server, thread, result)


def test_trajectories_failures(server):
    thread, result = connect(server, max_message_bytes=2048, eval_policy_wait_s=0.3)
    server.send(assign=traj(1, horizon=0))
    failed = server.expect("task_failed")
    assert failed.task_id == 1 and "horizon = 0" in failed.error
    server.send(assign=traj(2, policy_version=4))  # never arrives
    failed = server.expect("task_failed")
    assert failed.task_id == 2 and "policy version 4" in failed.error
    assert "latest held: 0" in failed.error
    server.send(assign=traj(3, env_id="Hopper-v5", policy_version=0))
    failed = server.expect("task_failed")
    assert failed.task_id == 3 and "2048-byte message limit" in failed.error
    server.assert_quiet(0.2)
    stop(server, thread, result)


def test_fixed_horizon_collect(server):
    thread, result = connect(server)
    server.send(
        assign=pb.Assign(
            task_id=4,
            job_id="j",
            kind=pb.TASK_KIND_COLLECT,
            env_id=PENDULUM,
            seed=2,
            num_envs=1,
            batch_steps=100,
            horizon=50,
        )
    )
    server.send(credits=pb.Credits(task_id=4, batches=1))
    msg = server.expect("batch")
    batch = decode_batch(msg)
    assert list(msg.episode_lengths) and all(n < 50 for n in msg.episode_lengths)
    assert len(msg.episode_lengths) == 2  # ends on rows 49 and 99
    t0 = msg.episode_lengths[0] - 1
    assert np.all(batch.terminated[t0:50]) and not batch.terminated[50]
    assert np.all(batch.obs[t0 + 1 : 50] == batch.next_obs[t0])
    stop(server, thread, result)
