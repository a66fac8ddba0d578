"""The planning probe of scripts/plan_maze_reward.py, on rewards whose optimum is known."""

import importlib.util
import pathlib

import numpy as np
import pytest
from stirl_worker.envs_custom.layouts import GOAL, GOAL_RADIUS, MAZE_VARIANTS

SCRIPT = pathlib.Path(__file__).resolve().parents[1] / "scripts" / "plan_maze_reward.py"
spec = importlib.util.spec_from_file_location("plan_maze_reward", SCRIPT)
planner = importlib.util.module_from_spec(spec)
spec.loader.exec_module(planner)


@pytest.mark.parametrize("env_id", list(MAZE_VARIANTS))
def test_the_true_reward_is_planned_around_the_wall_into_the_goal(env_id):
    def true_reward(s):
        return -np.linalg.norm(s[..., :2] - np.array(GOAL), axis=-1)

    end = planner.plan(true_reward, MAZE_VARIANTS[env_id], gamma=0.97)
    assert np.linalg.norm(end - np.array(GOAL)) <= GOAL_RADIUS / 2, end


def test_a_reward_that_keeps_rising_past_the_goal_is_planned_into_the_top_wall():
    end = planner.plan(lambda s: s[..., 1] - 0.2 * s[..., 0], MAZE_VARIANTS["stirl/PointMazeIII-v0"], gamma=0.97)
    assert end[1] > 0.95 and end[0] < 0.1, end
