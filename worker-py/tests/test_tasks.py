import gymnasium as gym
import numpy as np
import pytest
from safetensors.numpy import save

from helpers import actor_tensors, collect_assign
from stirl_worker.envs import EnvPool, make_env
from stirl_worker.policy import Policy, PolicyError, load_actor
from stirl_worker.proto.stirl.v1 import worker_pb2
from stirl_worker.tasks import CollectTask, run_eval

RANDOM = Policy("job", 0, None)


def never() -> bool:
    return False


def constant_policy(mu: float) -> Policy:
    # constant, nearly deterministic action tanh(mu)
    t = actor_tensors(4, 1, hidden=(4,), log_std_bias=-20.0)
    t["mu.weight"][:] = 0.0
    t["mu.bias"][:] = mu
    return Policy("job", 9, load_actor(save(t)))


def push_right_policy() -> Policy:
    return constant_policy(5.0)  # full force: the pole falls within a few steps


def test_truncation_is_not_terminal_and_next_obs_is_final():
    pool = EnvPool(max_episode_steps=5)
    task = CollectTask(collect_assign(), pool, max_envs=8)
    # no force: the pole stays up for 5 steps, so every episode ends by truncation
    batch = task.collect(constant_policy(0.0), never)
    pool.close()
    n = task.num_envs
    assert batch.n == 23 and batch.obs.shape == (23, 4) and batch.actions.shape == (23, 1)
    ends = [row for row, _, _ in batch.episodes]
    assert ends == [8, 9, 18, 19]  # envs 0 and 1 alternate rows; 5 steps each
    assert all(length == 5 for _, _, length in batch.episodes)
    assert not batch.terminated.any()  # truncation is not terminal
    # rows are round-robin: the same env's next row follows n rows later
    for row in range(batch.n - n):
        if row in ends:  # the env was reset: next obs is the real final one, not the reset one
            assert not np.allclose(batch.obs[row + n], batch.next_obs[row])
        else:
            np.testing.assert_array_equal(batch.obs[row + n], batch.next_obs[row])
    # episode returns are the env reward summed over the episode
    for row, ret, length in batch.episodes:
        rows = [row - n * k for k in range(length)]
        assert ret == pytest.approx(float(batch.rewards[rows].sum()), rel=1e-5)


def test_termination_sets_the_terminated_byte():
    pool = EnvPool()
    task = CollectTask(collect_assign(num_envs=1, batch_steps=30), pool, max_envs=8)
    batch = task.collect(push_right_policy(), never)
    pool.close()
    assert batch.episodes, "full force must make the pendulum fall"
    assert sorted(np.flatnonzero(batch.terminated).tolist()) == [r for r, _, _ in batch.episodes]
    assert np.all(batch.actions > 0.99)


def test_random_actions_in_range():
    task = CollectTask(collect_assign(batch_steps=50), EnvPool(), 2)
    batch = task.collect(RANDOM, never)
    assert np.all(np.abs(batch.actions) <= 1.0) and batch.actions.std() > 0.3


def test_num_envs_capped_and_seeded_reset_reproducible():
    a = CollectTask(collect_assign(num_envs=5), EnvPool(), max_envs=3)
    b = CollectTask(collect_assign(num_envs=5), EnvPool(), max_envs=3)
    assert a.num_envs == 3
    ba, bb = a.collect(RANDOM, never), b.collect(RANDOM, never)
    np.testing.assert_array_equal(ba.obs, bb.obs)
    np.testing.assert_array_equal(ba.actions, bb.actions)


def test_reassignment_continues_episodes():
    pool = EnvPool()
    first = CollectTask(collect_assign(task_id=1, num_envs=1, batch_steps=3), pool, 4)
    b1 = first.collect(RANDOM, never)
    second = CollectTask(collect_assign(task_id=2, num_envs=1, batch_steps=3), pool, 4)
    b2 = second.collect(RANDOM, never)
    pool.close()
    if not b1.episodes:
        np.testing.assert_array_equal(b2.obs[0], b1.next_obs[-1])


def test_policy_dims_checked_against_env():
    task = CollectTask(collect_assign(), EnvPool(), 2)
    bad = Policy("job", 3, load_actor(save(actor_tensors(11, 3))))
    with pytest.raises(PolicyError, match="InvertedPendulum-v5"):
        task.check_policy(bad)


def test_eval_deterministic_and_seeded():
    assign = worker_pb2.Assign(
        task_id=5,
        job_id="job",
        kind=worker_pb2.TASK_KIND_EVAL,
        env_id="InvertedPendulum-v5",
        seed=100,
        episodes=3,
        policy_version=9,
    )
    policy = push_right_policy()
    r1 = run_eval(assign, policy, never, max_envs=2)
    r2 = run_eval(assign, policy, never, max_envs=1)
    assert (r1.task_id, r1.job_id, r1.policy_version) == (5, "job", 9)
    assert len(r1.returns) == len(r1.lengths) == 3
    assert list(r1.returns) == list(r2.returns) and list(r1.lengths) == list(r2.lengths)
    assert all(length < 50 for length in r1.lengths)
    assert list(r1.successes) == []  # InvertedPendulum reports no is_success


class ReportsSuccess(gym.Wrapper):
    """InvertedPendulum that calls an episode a success when it is truncated."""

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, reward, terminated, truncated, {**info, "is_success": truncated}


def test_eval_reports_successes_when_the_env_does():
    def make(env_id):
        env, info = make_env(env_id, max_episode_steps=4)
        return ReportsSuccess(env), info

    assign = worker_pb2.Assign(
        task_id=6, job_id="job", env_id="InvertedPendulum-v5", seed=1, episodes=2, policy_version=9
    )
    still = run_eval(assign, constant_policy(0.0), never, max_envs=2, make=make)
    assert list(still.successes) == [True, True] and list(still.lengths) == [4, 4]
    falls = run_eval(assign, push_right_policy(), never, max_envs=2, make=make)
    assert list(falls.successes) == [False, False]
