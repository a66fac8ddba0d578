"""`load_policy`: the same actions as the worker's own numpy actor on the same weights
(stirl_worker is only a test dependency here), SB3's shape conventions, the mapping
onto the env's action bounds, and seeded sampling."""

from __future__ import annotations

import numpy as np
import pytest
from safetensors.numpy import save, save_file

import stirl

worker_policy = pytest.importorskip("stirl_worker.policy")
worker_envs = pytest.importorskip("stirl_worker.envs")


class Box:
    def __init__(self, low, high):
        self.low, self.high = np.asarray(low), np.asarray(high)


def actor_tensors(obs_dim=4, hidden=(16, 8), act_dim=2, seed=0):
    rng = np.random.default_rng(seed)
    tensors, width = {}, obs_dim
    for k, h in enumerate(hidden, start=1):
        tensors[f"fc{k}.weight"] = rng.normal(size=(h, width)).astype(np.float32)
        tensors[f"fc{k}.bias"] = rng.normal(size=h).astype(np.float32)
        width = h
    for head in ("mu", "log_std"):
        tensors[f"{head}.weight"] = rng.normal(size=(act_dim, width)).astype(np.float32)
        tensors[f"{head}.bias"] = rng.normal(size=act_dim).astype(np.float32)
    return tensors


def test_actions_are_the_worker_s(tmp_path):
    tensors = actor_tensors()
    save_file(tensors, str(tmp_path / "policy.safetensors"))
    policy = stirl.load_policy(tmp_path)
    worker = worker_policy.load_actor(save(tensors))
    obs = np.random.default_rng(1).normal(size=(32, 4))
    np.testing.assert_array_equal(policy.predict(obs)[0], worker.deterministic(obs))
    assert (policy.obs_dim, policy.act_dim) == (4, 2)
    # The file itself loads as well as its folder.
    np.testing.assert_array_equal(
        stirl.load_policy(tmp_path / "policy.safetensors").predict(obs)[0],
        worker.deterministic(obs),
    )


def test_predict_follows_sb3_shapes_and_the_action_bounds(tmp_path):
    save_file(actor_tensors(), str(tmp_path / "policy.safetensors"))
    low, high = np.array([-3.0, 0.0]), np.array([3.0, 10.0])
    policy = stirl.load_policy(tmp_path, action_space=Box(low, high))
    one, state = policy.predict(np.ones(4))
    assert one.shape == (2,) and state is None
    batch, _ = policy.predict(np.ones((5, 4)))
    assert batch.shape == (5, 2)
    squashed = stirl.load_policy(tmp_path).predict(np.ones(4))[0]
    np.testing.assert_array_equal(one, worker_envs.rescale_action(squashed, low, high))
    with pytest.raises(ValueError, match=r"expected obs of shape \(4,\) or \(n, 4\)"):
        policy.predict(np.ones(3))
    with pytest.raises(ValueError, match="action_space has 1 dims; the policy acts in 2"):
        stirl.load_policy(tmp_path, action_space=Box([-1.0], [1.0]))


def test_sampling_is_seeded_and_stays_in_range(tmp_path):
    save_file(actor_tensors(), str(tmp_path / "policy.safetensors"))
    obs = np.zeros((100, 4))
    a = stirl.load_policy(tmp_path, seed=7).predict(obs, deterministic=False)[0]
    b = stirl.load_policy(tmp_path, seed=7).predict(obs, deterministic=False)[0]
    np.testing.assert_array_equal(a, b)
    assert np.all(np.abs(a) <= 1) and a.std(axis=0).min() > 0, "samples vary around tanh(mu)"


def test_broken_weights_are_refused(tmp_path):
    tensors = actor_tensors()
    del tensors["log_std.bias"]
    save_file(tensors, str(tmp_path / "policy.safetensors"))
    with pytest.raises(stirl.CheckpointError, match="no tensor log_std.bias"):
        stirl.load_policy(tmp_path)
    (tmp_path / "policy.safetensors").write_bytes(b"not safetensors")
    with pytest.raises(stirl.CheckpointError, match="not a safetensors file"):
        stirl.load_policy(tmp_path)


def test_a_dict_observation_is_acted_on_flat_in_gymnasiums_order(tmp_path):
    gym = pytest.importorskip("gymnasium")
    save_file(actor_tensors(), str(tmp_path / "policy.safetensors"))
    box = gym.spaces.Box(-np.inf, np.inf, (2,), np.float64)
    # Keys given out of order: the Dict sorts them, so "achieved" comes first.
    space = gym.spaces.Dict({"velocity": gym.spaces.Dict({"v": box}), "achieved": box})
    policy = stirl.load_policy(tmp_path, observation_space=space)
    rng = np.random.default_rng(2)
    one = {"velocity": {"v": rng.normal(size=2)}, "achieved": rng.normal(size=2)}
    np.testing.assert_array_equal(
        policy.predict(one)[0], policy.predict(gym.spaces.flatten(space, one))[0]
    )
    batch = {"velocity": {"v": rng.normal(size=(5, 2))}, "achieved": rng.normal(size=(5, 2))}
    flat = np.concatenate([batch["achieved"], batch["velocity"]["v"]], axis=1)
    np.testing.assert_array_equal(policy.predict(batch)[0], policy.predict(flat)[0])
    with pytest.raises(ValueError, match=r"the observation has no key 'velocity\.v'"):
        policy.predict({"velocity": {}, "achieved": np.zeros(2)})
    with pytest.raises(ValueError, match=r"observation_space=env\.observation_space"):
        stirl.load_policy(tmp_path).predict(one)
