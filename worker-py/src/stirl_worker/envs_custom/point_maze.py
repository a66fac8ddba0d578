"""PointMaze (docs/algorithms.md §9.1): a damped point mass in the unit square with one inner wall.

A real MuJoCo model, generated as MJCF from a `MazeLayout`: border walls and the inner wall are
box geoms, the point is a sphere on two slide joints (x, y) with damping and no gravity, driven by
two motors with ctrlrange [-1, 1]. The goal is a yellow site (no collision). Contacts are
frictionless (condim 1), so the point slides along walls instead of sticking to them.

Dynamics per axis: m·v' = gear·u - damping·v, so full force gives a terminal speed of
gear/damping = 0.45 per second with time constant m/damping = 0.2 s. One env step is
FRAME_SKIP × TIMESTEP = 0.05 s, so full force crosses the arena (y 0.1 → 0.9) in about
40 steps (40 measured; see tests/test_custom_envs.py).

The goal is a disc of radius 0.1 at (0.5, 0.8) (docs/algorithms.md, "PointMaze"). Success is the
point's centre inside it at the episode's last step; `reached` says it was inside at any step.
"""

from __future__ import annotations

import mujoco
import numpy as np
from gymnasium import Env, spaces

from stirl_worker.envs_custom.layouts import MAZE_VARIANTS, MazeLayout

TIMESTEP = 0.01
FRAME_SKIP = 5
MASS = 1.0
DAMPING = 5.0
GEAR = 2.25
CTRL_COST = 1e-3
MAX_SPEED = 1.0  # observation bound on |vx|, |vy|
_WALL_HALF_Z = 0.05  # boxes are 2-D in effect; the point moves in the plane z = 0


def _box(name: str, rect: tuple[float, float, float, float], rgba: str) -> str:
    x0, y0, x1, y1 = (float(v) for v in rect)
    cx, cy, hx, hy = (x0 + x1) / 2, (y0 + y1) / 2, (x1 - x0) / 2, (y1 - y0) / 2
    return (
        f'<geom name="{name}" type="box" pos="{cx!r} {cy!r} 0" '
        f'size="{hx!r} {hy!r} {_WALL_HALF_Z}" rgba="{rgba}"/>'
    )


def maze_xml(layout: MazeLayout) -> str:
    """The MJCF model for one layout."""
    walls = [_box(f"border_{i}", r, "0.4 0.4 0.4 1") for i, r in enumerate(layout.border_walls)]
    walls.append(_box("wall", layout.wall, "0.6 0.3 0.2 1"))
    gx, gy = layout.goal
    return f"""
<mujoco model="stirl_point_maze">
  <compiler angle="radian"/>
  <option timestep="{TIMESTEP}" gravity="0 0 0" integrator="implicitfast"/>
  <visual><global offwidth="480" offheight="480"/></visual>
  <default><geom condim="1" contype="1" conaffinity="1"/></default>
  <worldbody>
    <light pos="0.5 0.5 2" dir="0 0 -1" directional="true"/>
    <camera name="top" pos="0.5 0.5 1.6" xyaxes="1 0 0 0 1 0" fovy="45"/>
    <geom name="floor" type="plane" pos="0.5 0.5 -{_WALL_HALF_Z}" size="0.6 0.6 0.1"
          rgba="0.9 0.9 0.9 1" contype="0" conaffinity="0"/>
    {chr(10).join("    " + w for w in walls).strip()}
    <site name="goal" type="sphere" pos="{gx} {gy} 0" size="{layout.goal_radius}"
          rgba="1 0.9 0 0.8"/>
    <body name="point" pos="0 0 0">
      <joint name="x" type="slide" axis="1 0 0" damping="{DAMPING}" limited="false"/>
      <joint name="y" type="slide" axis="0 1 0" damping="{DAMPING}" limited="false"/>
      <geom name="point" type="sphere" size="{layout.point_radius}" mass="{MASS}"
            rgba="0.1 0.3 0.9 1"/>
    </body>
  </worldbody>
  <actuator>
    <motor name="fx" joint="x" gear="{GEAR}" ctrllimited="true" ctrlrange="-1 1"/>
    <motor name="fy" joint="y" gear="{GEAR}" ctrllimited="true" ctrlrange="-1 1"/>
  </actuator>
</mujoco>
"""


class PointMazeEnv(Env):
    """Observation (x, y, vx, vy); action a 2-D force in [-1, 1]²; reward -‖p-goal‖ - 0.001‖a‖².

    Never terminates; the registered ids truncate at 100 steps (TimeLimit). `info["is_success"]`
    is True while the point is inside the goal disc (within `layout.goal_radius` of its centre),
    on reset and every step, so its value at the last step is the episode's success.
    `info["reached"]` is True from the first step inside the disc until the next reset.
    """

    metadata = {
        "render_modes": ["rgb_array"],
        "render_fps": int(round(1 / (TIMESTEP * FRAME_SKIP))),
    }

    def __init__(
        self,
        variant: str = "stirl/PointMaze-v0",
        layout: MazeLayout | None = None,
        render_mode: str | None = None,
    ) -> None:
        if layout is None:
            if variant not in MAZE_VARIANTS:
                raise ValueError(f"unknown PointMaze variant {variant!r}")
            layout = MAZE_VARIANTS[variant]
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"unsupported render_mode {render_mode!r}")
        self.variant = variant
        self.layout = layout
        self.render_mode = render_mode
        self.model = mujoco.MjModel.from_xml_string(maze_xml(layout))
        self.data = mujoco.MjData(self.model)
        self.dt = TIMESTEP * FRAME_SKIP
        self._goal = np.asarray(layout.goal, dtype=np.float64)
        self._renderer = None
        self._reached = False
        # Positions stay inside the unit square; each velocity component stays below the
        # terminal speed GEAR / DAMPING = 0.45 (contacts only slow the point down).
        self.observation_space = spaces.Box(
            low=np.array([0.0, 0.0, -MAX_SPEED, -MAX_SPEED]),
            high=np.array([1.0, 1.0, MAX_SPEED, MAX_SPEED]),
            dtype=np.float64,
        )
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float64)

    # Geometry shortcuts for plotting code.
    @property
    def wall(self) -> tuple[float, float, float, float]:
        return self.layout.wall

    @property
    def goal(self) -> np.ndarray:
        return self._goal.copy()

    @property
    def position(self) -> np.ndarray:
        return self.data.qpos[:2].copy()

    def _obs(self) -> np.ndarray:
        return np.concatenate([self.data.qpos[:2], self.data.qvel[:2]]).astype(np.float64)

    def _distance(self) -> float:
        return float(np.linalg.norm(self.data.qpos[:2] - self._goal))

    def _info(self) -> dict:
        dist = self._distance()
        inside = dist <= self.layout.goal_radius
        self._reached = self._reached or inside
        return {"is_success": inside, "reached": self._reached, "distance": dist}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        mujoco.mj_resetData(self.model, self.data)
        noise = self.layout.start_noise
        start = np.asarray(self.layout.start) + self.np_random.uniform(-noise, noise, size=2)
        self.data.qpos[:2] = start
        self.data.qvel[:2] = 0.0
        mujoco.mj_forward(self.model, self.data)
        self._reached = False
        return self._obs(), self._info()

    def step(self, action):
        a = np.clip(np.asarray(action, dtype=np.float64).reshape(2), -1.0, 1.0)
        self.data.ctrl[:] = a
        mujoco.mj_step(self.model, self.data, nstep=FRAME_SKIP)
        info = self._info()
        reward = -info["distance"] - CTRL_COST * float(a @ a)
        return self._obs(), reward, False, False, info

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        if self._renderer is None:
            self._renderer = mujoco.Renderer(self.model, 480, 480)
        self._renderer.update_scene(self.data, camera="top")
        return self._renderer.render()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
