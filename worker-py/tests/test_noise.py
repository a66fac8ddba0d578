"""Correlated exploration noise (sac.noise_correlation): the AR(1) process itself, and
COLLECT tasks sampling their actions with it."""

import numpy as np
import pytest
from safetensors.numpy import save

import stirl_worker  # noqa: F401  (registers stirl/PointMaze-v0)
from helpers import actor_tensors, collect_assign
from stirl_worker.envs import EnvPool
from stirl_worker.noise import next_noise
from stirl_worker.policy import Policy, load_actor
from stirl_worker.tasks import CollectTask


def test_each_env_continues_its_own_noise_and_a_new_episode_starts_fresh():
    prev = np.array([0.5, -2.0])
    got = next_noise([None, prev], 0.6, 2, np.random.default_rng(4))
    fresh = np.random.default_rng(4).standard_normal((2, 2))
    np.testing.assert_array_equal(got[0], fresh[0])  # episode start: a plain draw
    np.testing.assert_allclose(got[1], 0.6 * prev + 0.8 * fresh[1])  # sqrt(1 - 0.36) = 0.8


@pytest.mark.parametrize("rho", [0.0, 0.5, 0.9])
def test_the_process_keeps_unit_variance_with_lag_one_correlation_rho(rho):
    rng = np.random.default_rng(0)
    prev, steps = [None], []
    for _ in range(20_000):
        eps = next_noise(prev, rho, 1, rng)
        prev = [eps[0]]
        steps.append(eps[0, 0])
    x = np.array(steps)
    assert x.var() == pytest.approx(1.0, abs=0.06)
    assert np.corrcoef(x[:-1], x[1:])[0, 1] == pytest.approx(rho, abs=0.03)


def wide_policy() -> Policy:
    """mu = 0 and std = 1 everywhere, so each action is tanh of its noise."""
    t = actor_tensors(4, 2, hidden=(4,), log_std_bias=0.0)
    t["mu.weight"][:] = 0.0
    t["mu.bias"][:] = 0.0
    t["log_std.weight"][:] = 0.0
    return Policy("job", 1, load_actor(save(t)))


def collected_noise(rho: float, steps: int) -> np.ndarray:
    assign = collect_assign(
        env_id="stirl/PointMaze-v0", seed=3, num_envs=1, batch_steps=steps, noise_correlation=rho
    )
    batch = CollectTask(assign, EnvPool(), 1).collect(wide_policy(), lambda: False)
    return np.arctanh(np.clip(batch.actions.astype(np.float64), -0.999999, 0.999999))


def test_collect_samples_white_noise_by_default_and_correlated_noise_when_asked():
    white = collected_noise(0.0, 100)  # one whole 100-step episode
    # rho = 0 draws what Actor.sample always drew: the same seeded actions.
    want = np.tanh(np.random.default_rng(3).standard_normal((100, 2)).astype(np.float32))
    np.testing.assert_allclose(np.tanh(white), want, atol=1e-5)
    lag1 = lambda e: np.mean([np.corrcoef(e[:-1, k], e[1:, k])[0, 1] for k in range(2)])  # noqa: E731
    assert abs(lag1(white)) < 0.2
    assert lag1(collected_noise(0.9, 100)) > 0.7
