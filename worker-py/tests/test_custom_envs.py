"""The stirl/ custom envs: PointMaze family (docs/algorithms.md §9.1) and broken-leg Ants (§9.2)."""

import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import stirl_worker  # noqa: F401  (registers the stirl/ envs)
from stirl_worker.envs import make_env, registry_env_ids
from stirl_worker.envs_custom import ANT_BROKEN_LEGS, ANT_IDS, ENV_IDS, MAZE_IDS
from stirl_worker.envs_custom.ant_broken import leg_joint_names
from stirl_worker.envs_custom.layouts import MAZE_VARIANTS
from stirl_worker.envs_custom.scripted_expert import WaypointExpert

ALL_JOINTS = [j for leg in (1, 2, 3, 4) for j in leg_joint_names(leg)]


# ---------------------------------------------------------------- registration


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_env_makes_with_spaces_and_time_limit(env_id):
    env, info = make_env(env_id)
    try:
        assert env_id in registry_env_ids()
        assert isinstance(env, gym.wrappers.TimeLimit)
        if env_id in MAZE_IDS:
            assert (info.obs_dim, info.act_dim, info.max_episode_steps) == (4, 2, 100)
        else:
            assert (info.obs_dim, info.act_dim, info.max_episode_steps) == (105, 8, 1000)
        assert np.all(info.act_low == -1.0) and np.all(info.act_high == 1.0)
        obs, _ = env.reset(seed=0)
        assert env.observation_space.contains(obs)
    finally:
        env.close()


def test_expected_ids():
    assert set(ENV_IDS) == {
        "stirl/PointMaze-v0",
        "stirl/PointMazeI-v0",
        "stirl/PointMazeII-v0",
        "stirl/PointMazeIII-v0",
        "stirl/PointMazeIV-v0",
        "stirl/PointMazeV-v0",
        "stirl/AntBroken1-v0",
        "stirl/AntBroken2-v0",
        "stirl/AntBroken3-v0",
    }


def test_plain_import_registers():
    code = (
        "import gymnasium as gym, stirl_worker; "
        "gym.make('stirl/PointMaze-v0'); "
        "assert 'stirl/AntBroken3-v0' in gym.registry"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


# Ant-v5's own observation space is unbounded, which the checker warns about.
@pytest.mark.filterwarnings("ignore:.*infinity:UserWarning")
@pytest.mark.parametrize("env_id", ["stirl/PointMaze-v0", "stirl/AntBroken2-v0"])
def test_gymnasium_env_checker(env_id):
    env = gym.make(env_id)
    check_env(env.unwrapped, skip_render_check=True)
    env.close()


# ---------------------------------------------------------------- PointMaze


def _layout(env_id):
    return MAZE_VARIANTS[env_id]


def test_layouts_match_spec():
    spec = {  # id: (anchored, length, height), docs/algorithms.md §9.1
        "stirl/PointMaze-v0": ("left", 2 / 3, 1 / 2),
        "stirl/PointMazeI-v0": ("left", 2 / 3, 1 / 3),
        "stirl/PointMazeII-v0": ("left", 2 / 3, 2 / 3),
        "stirl/PointMazeIII-v0": ("left", 1 / 3, 1 / 2),
        "stirl/PointMazeIV-v0": ("right", 2 / 3, 1 / 2),
        "stirl/PointMazeV-v0": ("right", 1 / 3, 1 / 2),
    }
    for env_id, (anchored, length, height) in spec.items():
        env = gym.make(env_id)
        lay = env.unwrapped.layout
        assert (lay.anchored, lay.length, lay.height) == (anchored, length, height)
        x0, y0, x1, y1 = lay.wall
        assert (y0, y1) == pytest.approx((height - 0.02, height + 0.02))
        assert (x0, x1) == pytest.approx((0.0, length) if anchored == "left" else (1 - length, 1))
        assert lay.start == (0.5, 0.1) and lay.goal == (0.5, 0.8) and lay.goal_radius == 0.1
        # The MuJoCo model's inner wall box is the layout's rectangle.
        m = env.unwrapped.model
        g = m.geom("wall").id
        assert m.geom_pos[g][:2] == pytest.approx([(x0 + x1) / 2, (y0 + y1) / 2])
        assert m.geom_size[g][:2] == pytest.approx([(x1 - x0) / 2, (y1 - y0) / 2])
        assert m.geom("point").size[0] == pytest.approx(0.03)
        assert m.site("goal").pos[:2] == pytest.approx([0.5, 0.8])
        assert m.site("goal").size[0] == pytest.approx(0.1)  # the drawn disc is the success disc
        env.close()


def _run(env, policy, seed=0):
    """Runs one whole episode (to the TimeLimit); returns obs list, last info, steps."""
    obs, info = env.reset(seed=seed)
    observations = [obs]
    for t in range(1, 1000):
        obs, _, terminated, truncated, info = env.step(policy(obs))
        observations.append(obs)
        assert terminated is False
        assert isinstance(info["is_success"], bool)
        if truncated:
            return observations, info, t
    raise AssertionError("no truncation")


def _detour_policy(layout):
    """The scripted expert: through the middle of the gap at the wall's free end, then the goal."""
    expert = WaypointExpert(layout)
    return expert.act


def _straight_policy(obs):
    d = np.array([0.5, 0.8]) - obs[:2]
    return d / np.abs(d).max()  # full force, straight at the goal


# The straight start→goal path is x ≈ 0.5. Walls of length 2/3 cover it; the spec's walls of
# length 1/3 (III: x ∈ [0, 1/3], V: x ∈ [2/3, 1]) do not, so there the straight line is free.
STRAIGHT_BLOCKED = {
    "stirl/PointMaze-v0",
    "stirl/PointMazeI-v0",
    "stirl/PointMazeII-v0",
    "stirl/PointMazeIV-v0",
}


@pytest.mark.parametrize("env_id", MAZE_IDS)
def test_straight_line_vs_wall(env_id):
    lay = _layout(env_id)
    x0, _, x1, _ = lay.wall
    assert (x0 < 0.45 and x1 > 0.55) == (env_id in STRAIGHT_BLOCKED)
    env = gym.make(env_id)
    observations, info, steps = _run(env, _straight_policy)
    assert steps == 100
    ys = np.array([o[1] for o in observations])
    if env_id in STRAIGHT_BLOCKED:
        # Stopped by the wall's underside, less the point's radius (and a little contact slack).
        assert ys.max() < lay.height - 0.02 - 0.03 + 0.005
        assert not info["is_success"]
    else:
        assert info["is_success"]
    env.close()


@pytest.mark.parametrize("env_id", MAZE_IDS)
def test_wall_blocks_a_push_from_beneath_it(env_id):
    """Move under the wall's middle, then push straight up: the point stays below the wall."""
    lay = _layout(env_id)
    x0, _, x1, _ = lay.wall
    xm = (x0 + x1) / 2
    env = gym.make(env_id)

    def policy(obs):
        if abs(obs[0] - xm) > 0.02 and obs[1] < lay.height - 0.1:
            return np.array([np.clip(20 * (xm - obs[0]), -1, 1), 0.0])
        return np.array([0.0, 1.0])

    observations, info, _ = _run(env, policy)
    assert max(o[1] for o in observations) < lay.height - 0.05 + 0.005
    assert not info["is_success"]
    env.close()


@pytest.mark.parametrize("env_id", MAZE_IDS)
def test_detour_reaches_goal(env_id):
    env = gym.make(env_id)
    for seed in (0, 1, 2):
        _, info, steps = _run(env, _detour_policy(_layout(env_id)), seed=seed)
        assert steps == 100
        assert info["is_success"] is True  # what the worker reads on the last step
        assert info["reached"] is True
        assert info["distance"] < 0.02  # it holds the disc's centre
    env.close()


@pytest.mark.parametrize("env_id", ["stirl/PointMazeIII-v0", "stirl/PointMazeV-v0", "IV-free"])
def test_full_force_crosses_in_about_40_steps(env_id):
    """y 0.1 → 0.9 under full upward force along a free path (measured: 40 steps)."""
    env = gym.make("stirl/PointMazeIV-v0" if env_id == "IV-free" else env_id)
    obs, _ = env.reset(seed=0)
    if env_id == "IV-free":  # IV's free side is x ∈ [0, 1/3]; start under it instead
        u = env.unwrapped
        u.data.qpos[:2] = [1 / 6, 0.1]
        obs = u._obs()
    assert obs[1] == pytest.approx(0.1, abs=0.021)
    steps = 0
    while obs[1] < 0.9 and steps < 100:
        obs, *_ = env.step(np.array([0.0, 1.0]))
        steps += 1
    assert 25 <= steps <= 60, steps
    env.close()


def test_reward_formula_and_success_flag():
    env = gym.make("stirl/PointMaze-v0")
    rng = np.random.default_rng(0)
    obs, info = env.reset(seed=3)
    assert info["is_success"] is False
    goal = np.array([0.5, 0.8])
    for _ in range(100):
        a = rng.uniform(-1, 1, size=2)
        obs, r, terminated, truncated, info = env.step(a)
        dist = np.linalg.norm(obs[:2] - goal)
        assert r == pytest.approx(-dist - 0.001 * float(a @ a), abs=1e-12)
        assert info["is_success"] == bool(dist <= 0.1)
        assert terminated is False
    assert truncated is True
    env.close()


def test_maze_seeding_is_deterministic():
    def trajectory(seed):
        env = gym.make("stirl/PointMazeII-v0")
        rng = np.random.default_rng(7)
        obs, _ = env.reset(seed=seed)
        out = [obs]
        for _ in range(100):
            obs, r, *_ = env.step(rng.uniform(-1, 1, size=2))
            out.append(np.append(obs, r))
        env.close()
        return out

    a, b, c = trajectory(5), trajectory(5), trajectory(6)
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert not np.array_equal(a[0], c[0])
    assert np.all(np.abs(a[0][:2] - [0.5, 0.1]) <= 0.02) and np.all(a[0][2:] == 0)


# ---------------------------------------------------------------- broken Ant


def _joint_traj(env_id, action, steps=50, seed=0):
    """Leg joint angles (qpos of hip_N/ankle_N, ordered as ALL_JOINTS) over `steps` steps."""
    env = gym.make(env_id, terminate_when_unhealthy=False)
    env.reset(seed=seed)
    u = env.unwrapped
    adr = [u.model.joint(j).qposadr[0] for j in ALL_JOINTS]
    out = []
    for _ in range(steps):
        env.step(action)
        out.append(u.data.qpos[adr].copy())
    full_qpos = u.data.qpos.copy()
    env.close()
    return np.array(out), full_qpos


def _broken_joints(env_id):
    return [j for leg in ANT_BROKEN_LEGS[env_id] for j in leg_joint_names(leg)]


@pytest.mark.parametrize("env_id", ANT_IDS)
def test_broken_gears(env_id):
    env = gym.make(env_id)
    m = env.unwrapped.model
    broken = set(_broken_joints(env_id))
    for i in range(m.nu):
        joint = m.joint(m.actuator_trnid[i, 0]).name
        assert m.actuator_gear[i, 0] == (0.0 if joint in broken else 150.0), joint
    env.close()


def test_broken_leg_mapping():
    # +x is forward in Ant-v5 (the reward is x velocity), +y is left.
    assert ANT_BROKEN_LEGS["stirl/AntBroken1-v0"] == (3,)  # back-right: hip at (-0.2, -0.2)
    assert ANT_BROKEN_LEGS["stirl/AntBroken2-v0"] == (2, 3)  # both with hip x = -0.2
    assert ANT_BROKEN_LEGS["stirl/AntBroken3-v0"] == (2, 3, 4)  # all but leg 1 at (+0.2, +0.2)
    env = gym.make("Ant-v5")
    m, d = env.unwrapped.model, env.unwrapped.data
    env.reset(seed=0)
    torso = d.xpos[m.body("torso").id]
    side = {}
    for leg in (1, 2, 3, 4):
        # The hip's body is the one the hip joint sits in.
        x, y = d.xpos[m.jnt_bodyid[m.joint(f"hip_{leg}").id]][:2] - torso[:2]
        side[leg] = ("front" if x > 0 else "back") + "-" + ("left" if y > 0 else "right")
    assert side == {1: "front-left", 2: "back-left", 3: "back-right", 4: "front-right"}
    env.close()


# Joint movement under full actuation, measured as the largest deviation (rad) over 50 steps
# from the same env's zero-action trajectory (same seed), which holds the gravity-driven sag and
# the reset's snap of the ankles into their joint ranges (about 1.3 rad for every ankle, driven
# or not). Measured: broken joints deviate at most 0.22 (they are only dragged by the body that
# the healthy legs move); healthy joints deviate 0.50-0.85, and in Ant-v5 the same joints that
# are broken here deviate 0.52-0.81. The thresholds sit between.
BROKEN_MAX_DEV = 0.3
DRIVEN_MIN_DEV = 0.45


@pytest.mark.parametrize("env_id", ANT_IDS)
@pytest.mark.parametrize("a", [1.0, -1.0])
def test_broken_legs_do_not_move_under_full_actuation(env_id, a):
    broken = [ALL_JOINTS.index(j) for j in _broken_joints(env_id)]
    healthy = [i for i in range(len(ALL_JOINTS)) if i not in broken]
    full = np.full(8, a)

    sag, _ = _joint_traj(env_id, np.zeros(8))
    driven, _ = _joint_traj(env_id, full)
    dev = np.abs(driven - sag).max(axis=0)
    assert dev[broken].max() < BROKEN_MAX_DEV, dict(zip(ALL_JOINTS, dev.round(3), strict=True))
    assert dev[healthy].min() > DRIVEN_MIN_DEV, dict(zip(ALL_JOINTS, dev.round(3), strict=True))

    ref_sag, _ = _joint_traj("Ant-v5", np.zeros(8))
    ref_driven, _ = _joint_traj("Ant-v5", full)
    ref_dev = np.abs(ref_driven - ref_sag).max(axis=0)
    assert ref_dev.min() > DRIVEN_MIN_DEV  # in the healthy Ant those joints move a lot


@pytest.mark.parametrize("env_id", ANT_IDS)
def test_broken_legs_actions_have_no_effect(env_id):
    """Changing only the broken legs' action components leaves the physics bit-for-bit equal."""
    env = gym.make(env_id)
    m = env.unwrapped.model
    broken_act = list(env.unwrapped.broken_actuators)
    assert len(broken_act) == 2 * len(ANT_BROKEN_LEGS[env_id])
    assert all(m.actuator_gear[i, 0] == 0.0 for i in broken_act)
    env.close()
    a1 = np.full(8, 1.0)
    a2 = a1.copy()
    a2[broken_act] = -1.0
    t1, q1 = _joint_traj(env_id, a1, steps=30)
    t2, q2 = _joint_traj(env_id, a2, steps=30)
    assert np.array_equal(t1, t2) and np.array_equal(q1, q2)
    # In Ant-v5 the same change moves those legs a lot.
    r1, _ = _joint_traj("Ant-v5", a1, steps=30)
    r2, _ = _joint_traj("Ant-v5", a2, steps=30)
    assert np.abs(r1 - r2).max() > DRIVEN_MIN_DEV


def test_ant_seeding_is_deterministic():
    def trajectory(seed):
        env = gym.make("stirl/AntBroken2-v0")
        rng = np.random.default_rng(1)
        obs, _ = env.reset(seed=seed)
        out = [obs]
        for _ in range(30):
            obs, r, *_ = env.step(rng.uniform(-1, 1, size=8))
            out.append(np.append(obs, r))
        env.close()
        return out

    a, b, c = trajectory(4), trajectory(4), trajectory(5)
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert not np.array_equal(a[0], c[0])


def test_reached_stays_true_after_leaving_the_disc_and_success_does_not():
    """V's straight path is free: ride up through the goal disc into the top wall."""
    env = gym.make("stirl/PointMazeV-v0")
    obs, info = env.reset(seed=0)
    assert (info["is_success"], info["reached"]) == (False, False)
    seen = []
    for _ in range(100):
        obs, _, _, truncated, info = env.step(np.array([0.0, 1.0]))
        seen.append((info["is_success"], info["reached"]))
    assert truncated and obs[1] > 0.95  # resting against the top wall, 0.17+ above the goal
    assert any(inside for inside, _ in seen), "the straight path crosses the disc"
    assert (info["is_success"], info["reached"]) == (False, True)
    env.reset(seed=1)
    assert env.unwrapped._info()["reached"] is False  # reset clears it
    env.close()
