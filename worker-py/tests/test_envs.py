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


class _GoalEnv(gym.Env):
    """A goal env as Gymnasium-Robotics writes them: a Dict of Boxes, nested once."""

    observation_space = gym.spaces.Dict(
        {
            "observation": gym.spaces.Box(-1.0, 1.0, (3,), np.float64),
            "goal": gym.spaces.Dict({"desired": gym.spaces.Box(-1.0, 1.0, (2,), np.float64)}),
        }
    )
    action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return {
            "observation": np.array([0.1, 0.2, 0.3]),
            "goal": {"desired": np.array([0.4, 0.5])},
        }, {}

    def step(self, action):
        obs = {"observation": np.array([0.6, 0.7, 0.8]), "goal": {"desired": np.array([0.9, 1.0])}}
        return obs, 0.0, False, False, {}


def test_a_dict_observation_of_boxes_is_presented_flat_in_gymnasiums_order():
    gym.register("stirl-test/GoalEnv-v0", entry_point=_GoalEnv, max_episode_steps=5)
    env, info = make_env("stirl-test/GoalEnv-v0")
    assert info.obs_dim == 5 and info.max_episode_steps == 5
    obs, _ = env.reset(seed=0)
    # The Dict's keys in order ("goal" sorts before "observation"), each flattened.
    np.testing.assert_allclose(obs, [0.4, 0.5, 0.1, 0.2, 0.3])
    np.testing.assert_allclose(
        obs, gym.spaces.flatten(_GoalEnv.observation_space, env.unwrapped.reset()[0])
    )
    assert env.step(np.zeros(2))[0].tolist() == [0.9, 1.0, 0.6, 0.7, 0.8]
