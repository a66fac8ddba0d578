import gymnasium as gym
import numpy as np
import pytest

from stirl_worker.envs import EnvError, make_env, registry_env_ids, rescale_action
from stirl_worker.proto.stirl.v1 import worker_pb2
from stirl_worker.tasks import describe


def test_rescale_asymmetric_box():
    space = gym.spaces.Box(
        low=np.array([-2.0, 0.0, 1.0]), high=np.array([1.0, 4.0, 1.5]), dtype=np.float64
    )
    a = np.array([[-1.0, -1.0, -1.0], [1.0, 1.0, 1.0], [0.0, 0.0, 0.0], [0.5, -0.5, 0.2]])
    got = rescale_action(a, space.low.astype(np.float64), space.high.astype(np.float64))
    expected = np.array(
        [
            [-2.0, 0.0, 1.0],
            [1.0, 4.0, 1.5],
            [-0.5, 2.0, 1.25],
            [-2.0 + 0.75 * 3.0, 0.25 * 4.0, 1.0 + 0.6 * 0.5],
        ]
    )
    np.testing.assert_allclose(got, expected)


def test_describe_real_env():
    msg = describe(
        worker_pb2.Assign(task_id=4, env_id="Hopper-v5", kind=worker_pb2.TASK_KIND_DESCRIBE)
    )
    assert (msg.task_id, msg.env_id, msg.obs_dim, msg.act_dim) == (4, "Hopper-v5", 11, 3)
    assert list(msg.act_low) == [-1.0] * 3 and list(msg.act_high) == [1.0] * 3
    assert msg.max_episode_steps == 1000
    pendulum = describe(worker_pb2.Assign(task_id=5, env_id="InvertedPendulum-v5"))
    assert (pendulum.obs_dim, pendulum.act_dim) == (4, 1)
    assert list(pendulum.act_low) == [-3.0] and list(pendulum.act_high) == [3.0]


def test_unknown_env_is_a_clear_error():
    with pytest.raises(EnvError, match="cannot make env 'NoSuchEnv-v9'"):
        make_env("NoSuchEnv-v9")


def test_non_box_space_is_rejected():
    with pytest.raises(EnvError, match="CartPole-v1.*only Box"):
        make_env("CartPole-v1")


def test_registry_ids_sorted():
    ids = registry_env_ids()
    assert ids == sorted(ids) and "Hopper-v5" in ids
