import numpy as np
import pytest
from safetensors.numpy import save

from helpers import actor_weights
from stirl_worker.policy import PolicyError, PolicyStore, load_actor


def tiny_weights(log_std_bias: float) -> bytes:
    # obs_dim 2 -> fc1 (2 units, ReLU) -> act_dim 1
    return save(
        {
            "fc1.weight": np.array([[1.0, -1.0], [0.5, 2.0]], np.float32),
            "fc1.bias": np.array([0.0, -1.0], np.float32),
            "mu.weight": np.array([[1.0, -0.5]], np.float32),
            "mu.bias": np.array([0.25], np.float32),
            "log_std.weight": np.array([[0.0, 0.0]], np.float32),
            "log_std.bias": np.array([log_std_bias], np.float32),
        }
    )


def test_deterministic_forward_matches_hand_computation():
    actor = load_actor(tiny_weights(0.0))
    assert (actor.obs_dim, actor.act_dim) == (2, 1)
    obs = np.array([[1.0, 0.5], [2.0, 0.0], [-1.0, 1.0]])
    # row 0: h = relu([1 - 0.5, 0.5 + 1 - 1]) = [0.5, 0.5];  mu = 0.5 - 0.25 + 0.25 = 0.5
    # row 1: h = relu([2, 1 - 1]) = [2, 0];                  mu = 2 + 0.25 = 2.25
    # row 2: h = relu([-2, -0.5 + 2 - 1]) = [0, 0.5];        mu = -0.25 + 0.25 = 0
    expected = np.tanh(np.array([[0.5], [2.25], [0.0]]))
    np.testing.assert_allclose(actor.deterministic(obs), expected, rtol=1e-6, atol=1e-7)


@pytest.mark.parametrize("bias,clamped", [(10.0, 2.0), (-50.0, -20.0), (0.5, 0.5)])
def test_log_std_is_clamped(bias, clamped):
    actor = load_actor(tiny_weights(bias))
    obs = np.array([[2.0, 0.0]])
    got = actor.sample(obs, np.random.default_rng(3))
    noise = np.random.default_rng(3).standard_normal((1, 1)).astype(np.float32)
    expected = np.tanh(2.25 + np.exp(clamped) * noise)
    np.testing.assert_allclose(got, expected, rtol=1e-5, atol=1e-7)


def test_depth_is_inferred_from_names():
    actor = load_actor(actor_weights(5, 3, hidden=(7, 6, 4)))
    assert len(actor.hidden) == 3
    assert actor.deterministic(np.zeros((9, 5))).shape == (9, 3)
    assert np.all(np.abs(actor.sample(np.ones((9, 5)), np.random.default_rng(0))) <= 1)


def test_env_dims_mismatch_is_a_clear_error():
    actor = load_actor(actor_weights(4, 1))
    actor.check_dims(4, 1)
    with pytest.raises(PolicyError, match=r"obs_dim=4, act_dim=1.*Hopper-v5 has obs_dim=11"):
        actor.check_dims(11, 3, "Hopper-v5")


def test_inconsistent_or_missing_tensors_are_rejected():
    from helpers import actor_tensors

    bad = actor_tensors(4, 1, hidden=(8, 8))
    bad["fc2.weight"] = np.zeros((8, 5), np.float32)
    with pytest.raises(PolicyError, match="fc2.weight"):
        load_actor(save(bad))
    missing = actor_tensors(4, 1)
    del missing["log_std.bias"]
    with pytest.raises(PolicyError, match="log_std.bias"):
        load_actor(save(missing))
    with pytest.raises(PolicyError, match="safetensors"):
        load_actor(b"not safetensors")


def test_obs_norm_metadata_is_noticed():
    assert load_actor(actor_weights(4, 1, metadata={"obs_norm": "{}"})).has_obs_norm
    assert not load_actor(actor_weights(4, 1)).has_obs_norm


def test_policy_store_versions():
    store = PolicyStore(keep=2)
    assert store.latest("j").version == 0 and store.latest("j").actor is None
    assert store.at_least("j", 0).actor is None
    assert store.at_least("j", 1) is None
    store.update("j", 1, actor_weights(4, 1))
    store.update("j", 3, actor_weights(4, 1))
    assert store.at_least("j", 1).version == 1
    assert store.at_least("j", 2).version == 3
    assert store.at_least("j", 4) is None
    store.update("j", 5, actor_weights(4, 1))
    assert store.at_least("j", 1).version == 5  # v1 fell out: the latest newer one
    assert store.exact("j", 1) is None and store.exact("j", 5).version == 5
    # A re-queued task brings v1 back after v5: it is kept (eviction goes by arrival),
    # v3 is the one that falls out, and the latest stays v5.
    store.update("j", 1, actor_weights(4, 1))
    assert store.exact("j", 1).version == 1 and store.exact("j", 3) is None
    assert store.latest("j").version == 5
    store.update("j", 0, b"")
    assert store.latest("j").actor is None
