"""Fixed-horizon episodes (Assign.horizon > 0): absorbing COLLECT and TRAJECTORIES."""

import gymnasium as gym
import numpy as np
import pytest
from safetensors.numpy import save

from helpers import actor_tensors
from stirl_worker.encoding import EncodingError, decode_trajectory
from stirl_worker.envs import EnvError, EnvPool, make_env
from stirl_worker.policy import Policy, load_actor
from stirl_worker.proto.stirl.v1 import worker_pb2
from stirl_worker.tasks import CollectTask, run_trajectories

RANDOM = Policy("job", 0, None)
PENDULUM = "InvertedPendulum-v5"
BIG = 8 * 1024 * 1024


def never() -> bool:
    return False


def constant_policy(mu: float) -> Policy:
    t = actor_tensors(4, 1, hidden=(4,), log_std_bias=-20.0)
    t["mu.weight"][:] = 0.0
    t["mu.bias"][:] = mu
    return Policy("job", 9, load_actor(save(t)))


PUSH = constant_policy(5.0)  # full force: the pole falls within a few steps
STILL = constant_policy(0.0)  # no force: the pole stays up


def noisy_policy() -> Policy:
    return Policy("job", 4, load_actor(save(actor_tensors(4, 1, hidden=(8,), log_std_bias=-0.5))))


def collect_assign(**kw) -> worker_pb2.Assign:
    base = dict(
        task_id=1,
        job_id="job",
        kind=worker_pb2.TASK_KIND_COLLECT,
        env_id=PENDULUM,
        seed=11,
        num_envs=1,
        batch_steps=120,
        horizon=50,
    )
    base.update(kw)
    return worker_pb2.Assign(**base)


def traj_assign(**kw) -> worker_pb2.Assign:
    base = dict(
        task_id=3,
        job_id="job",
        kind=worker_pb2.TASK_KIND_TRAJECTORIES,
        env_id=PENDULUM,
        seed=100,
        episodes=3,
        policy_version=9,
        horizon=50,
    )
    base.update(kw)
    return worker_pb2.Assign(**base)


def trajectories(assign, policy, max_bytes=BIG, make=make_env):
    return [decode_trajectory(m) for m in run_trajectories(assign, policy, never, max_bytes, make)]


# --- COLLECT ---------------------------------------------------------------------------


def test_collect_absorbs_after_termination_until_the_horizon():
    pool = EnvPool()
    batch = CollectTask(collect_assign(), pool, 4).collect(PUSH, never)
    pool.close()
    term = batch.terminated
    t0 = int(np.argmax(term))  # the step on which the env terminated
    assert term[t0] and t0 < 20, "full force must make the pendulum fall early"
    assert not term[:t0].any() and np.all(batch.rewards[:t0] == 1.0)
    terminal = batch.next_obs[t0]
    assert not np.array_equal(terminal, batch.obs[t0])  # the real terminal obs
    # absorbing part of the first episode: rows t0+1 .. 49
    absorbing = slice(t0 + 1, 50)
    assert np.all(batch.obs[absorbing] == terminal)
    assert np.all(batch.next_obs[absorbing] == terminal)
    assert np.all(batch.rewards[absorbing] == 0.0) and np.all(term[absorbing])
    assert np.all(batch.actions[absorbing] > 0.99)  # what the policy chose for the terminal obs
    # the episode lasts exactly 50 steps, reports its real return and length, and resets
    ends = [row for row, _, _ in batch.episodes]
    assert ends == [49, 99]
    _, ret, length = batch.episodes[0]
    assert length == t0 + 1 and ret == pytest.approx(float(batch.rewards[: t0 + 1].sum()))
    assert not term[50] and not np.array_equal(batch.obs[50], terminal)  # the reset obs
    # rows 100..119 belong to the third, still running episode
    assert len(batch.episodes) == 2


def test_collect_absorbing_actions_are_sampled_and_round_robin_holds():
    pool = EnvPool()
    task = CollectTask(collect_assign(num_envs=2, batch_steps=200, seed=5), pool, 4)
    batch = task.collect(RANDOM, never)
    pool.close()
    assert [row for row, _, _ in batch.episodes] == [98, 99, 198, 199]  # 50 steps per env
    for env in (0, 1):
        rows = np.arange(env, 100, 2)  # this env's first episode
        term = batch.terminated[rows]
        assert term.any(), "random actions must make the pendulum fall within 50 steps"
        t0 = int(np.argmax(term))
        assert np.all(term[t0:])
        after = rows[t0 + 1 :]
        assert np.all(batch.obs[after] == batch.next_obs[rows[t0]])
        assert np.all(batch.rewards[after] == 0.0)
        assert np.all(np.abs(batch.actions[after]) <= 1.0) and batch.actions[after].std() > 0.1
        # consecutive real rows chain obs; absorbing ones too
        np.testing.assert_array_equal(batch.obs[rows[1:]], batch.next_obs[rows[:-1]])
    lengths = [length for _, _, length in batch.episodes]
    assert all(1 <= length < 50 for length in lengths[:2])


def test_collect_horizon_sets_the_time_limit():
    # the pool's own limit (5) and the env's (1000) give way to the horizon (8)
    pool = EnvPool(max_episode_steps=5)
    task = CollectTask(collect_assign(horizon=8, batch_steps=24), pool, 4)
    batch = task.collect(STILL, never)
    pool.close()
    assert [(row, length) for row, _, length in batch.episodes] == [(7, 8), (15, 8), (23, 8)]
    assert not batch.terminated.any()  # the horizon is a truncation
    assert [ret for _, ret, _ in batch.episodes] == [8.0, 8.0, 8.0]


def test_collect_horizon_zero_is_unchanged():
    pool = EnvPool()
    batch = CollectTask(collect_assign(horizon=0, batch_steps=60), pool, 4).collect(PUSH, never)
    pool.close()
    ends = [row for row, _, _ in batch.episodes]
    assert len(ends) >= 2 and ends == np.flatnonzero(batch.terminated).tolist()
    first = ends[0]
    assert batch.rewards[first + 1] == 1.0  # the env was reset right after terminating
    assert not np.array_equal(batch.obs[first + 1], batch.next_obs[first])


def test_collect_envs_are_cached_per_horizon():
    pool = EnvPool()
    a = CollectTask(collect_assign(horizon=0), pool, 4)
    b = CollectTask(collect_assign(horizon=50), pool, 4)
    c = CollectTask(collect_assign(horizon=50, task_id=2), pool, 4)
    assert a.slots[0] is not b.slots[0] and b.slots[0] is c.slots[0]
    assert a.slots[0].env.spec.max_episode_steps == 1000
    assert b.slots[0].env.spec.max_episode_steps == 50
    pool.close()


# --- TRAJECTORIES ----------------------------------------------------------------------


def test_trajectories_absorbing_shapes_and_fields():
    msgs = list(run_trajectories(traj_assign(), PUSH, never, BIG))
    assert [m.episode for m in msgs] == [0, 1, 2]
    for m in msgs:
        assert (m.task_id, m.job_id, m.policy_version) == (3, "job", 9)
        assert (m.obs_dim, m.act_dim, m.steps) == (4, 1, 50)
        assert not m.HasField("success")  # InvertedPendulum reports no is_success
        t = decode_trajectory(m)
        assert t.obs.shape == (51, 4) and t.actions.shape == (50, 1)
        assert t.rewards.shape == t.terminated.shape == (50,)
        length = t.length
        assert 1 <= length < 20
        assert not t.terminated[: length - 1].any() and np.all(t.terminated[length - 1 :])
        # InvertedPendulum-v5 pays 1 per step the pole is up, 0 on the terminating one
        assert np.all(t.rewards[: length - 1] == 1.0) and np.all(t.rewards[length - 1 :] == 0.0)
        assert t.episode_return == float(length - 1)
        assert np.all(t.obs[length:] == t.obs[length])  # the terminal obs repeats
        assert not np.array_equal(t.obs[length], t.obs[length - 1])
        assert np.all(t.actions > 0.99)


def test_trajectories_match_the_env_step_by_step():
    t = trajectories(traj_assign(episodes=1, seed=7), PUSH)[0]
    env, info = make_env(PENDULUM, 50)
    obs, _ = env.reset(seed=7)
    np.testing.assert_allclose(t.obs[0], obs, rtol=1e-6)
    for k in range(t.length):
        obs, reward, *_ = env.step(t.actions[k] * 3.0)
        np.testing.assert_allclose(t.obs[k + 1], obs, rtol=1e-5, atol=1e-6)
        assert t.rewards[k] == reward
    env.close()


def test_trajectories_without_termination_run_the_full_horizon():
    for t in trajectories(traj_assign(horizon=20), STILL):
        assert t.length == 20 and not t.terminated.any() and t.episode_return == 20.0


def test_deterministic_trajectories_are_reproducible():
    policy = noisy_policy()
    a = list(run_trajectories(traj_assign(deterministic=True), policy, never, BIG))
    b = list(run_trajectories(traj_assign(deterministic=True), policy, never, BIG))
    assert [m.SerializeToString() for m in a] == [m.SerializeToString() for m in b]
    # different episodes start from different (seeded) states
    assert a[0].obs != a[1].obs


def test_stochastic_trajectories_follow_the_task_seed():
    policy = noisy_policy()
    a = trajectories(traj_assign(seed=1), policy)
    b = trajectories(traj_assign(seed=1), policy)
    c = trajectories(traj_assign(seed=2), policy)
    d = trajectories(traj_assign(seed=1, deterministic=True), policy)
    np.testing.assert_array_equal(a[2].actions, b[2].actions)
    assert not np.array_equal(a[0].actions, c[0].actions)
    assert not np.array_equal(a[0].actions, d[0].actions)


def test_random_policy_trajectories():
    ts = trajectories(traj_assign(policy_version=0), RANDOM)
    for t in ts:
        assert np.all(np.abs(t.actions) <= 1.0) and t.actions.std() > 0.3
        assert t.length < 50 and np.all(t.terminated[t.length - 1 :])


class ReportsSuccess(gym.Wrapper):
    """InvertedPendulum that reports is_success = terminated on every step."""

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, reward, terminated, truncated, {**info, "is_success": terminated}


def test_trajectory_success_is_read_on_the_last_real_step():
    def make(env_id, steps):
        env, info = make_env(env_id, steps)
        return ReportsSuccess(env), info

    falls = trajectories(traj_assign(episodes=2), PUSH, make=make)
    assert [t.success for t in falls] == [True, True]  # on the terminating step
    stays = trajectories(traj_assign(episodes=1, horizon=10), STILL, make=make)
    assert stays[0].success is False  # on step T


def test_trajectory_over_the_message_limit_fails_before_running():
    assign = traj_assign(env_id="Hopper-v5")
    with pytest.raises(EncodingError, match=r"takes up to \d+ bytes, over the 2048-byte"):
        list(run_trajectories(assign, RANDOM, never, 2048))


def test_trajectories_need_a_horizon():
    with pytest.raises(ValueError, match="horizon = 0"):
        list(run_trajectories(traj_assign(horizon=0), RANDOM, never, BIG))


def test_env_truncation_before_the_horizon_fails():
    def make(env_id, steps):
        return make_env(env_id, 5)  # ignores the horizon

    with pytest.raises(EnvError, match="truncated its episode after 5 steps"):
        trajectories(traj_assign(horizon=10), STILL, make=make)


def test_hopper_trajectories_zero_reward_once_absorbing():
    assign = traj_assign(env_id="Hopper-v5", seed=0, policy_version=0, horizon=100)
    for t in trajectories(assign, RANDOM):
        n = t.length
        assert n < 100, "random actions must make the hopper fall within 100 steps"
        assert t.obs.shape == (101, 11) and t.actions.shape == (100, 3)
        assert t.rewards[n - 1] != 0.0 and np.all(t.rewards[n:] == 0.0)
        assert t.episode_return == pytest.approx(float(t.rewards[:n].sum()), rel=1e-5)
        assert np.all(t.obs[n:] == t.obs[n]) and np.all(t.terminated[n - 1 :])
        assert t.actions[n:].std() > 0.3  # still sampled in the absorbing part
