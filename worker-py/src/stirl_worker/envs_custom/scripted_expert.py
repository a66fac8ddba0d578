"""A scripted PointMaze expert (docs/algorithms.md, "The demonstration").

It steers through two waypoints in the opening beside the inner wall's free end, one below the
wall and one above it, then to the goal disc's centre, where it holds the point still. The
waypoints come from the layout, so it solves every variant; the shipped demonstration is its
trajectory on the original maze (`scripts/make_demo_dataset.sh`). It is deliberately plain, a
"relatively poor" expert in the protocol's words: it does not cut corners, and it brakes late.
"""

from __future__ import annotations

import numpy as np

from stirl_worker.envs_custom.layouts import MazeLayout

# How far below and above the inner wall's centre line the waypoints lie.
BELOW = 0.10
ABOVE = 0.12
# A waypoint counts as passed within this distance.
PASS_RADIUS = 0.05
# Proportional gain on the position error: saturates (full force) beyond 0.05 from the target.
KP = 20.0
# Velocity damping at the goal; the env's own damping (5) does the rest.
KD = 2.0


def waypoints(layout: MazeLayout) -> list[tuple[float, float]]:
    """The targets in order: below and above the wall in the middle of its gap, then the goal."""
    x = sum(layout.gap) / 2
    return [(x, layout.height - BELOW), (x, layout.height + ABOVE), layout.goal]


class WaypointExpert:
    """A stateful controller: call `reset()` at each episode's start, then `act(obs)` per step."""

    def __init__(self, layout: MazeLayout, force: float = 1.0) -> None:
        self.targets = [np.asarray(t, dtype=np.float64) for t in waypoints(layout)]
        self.force = force  # the largest |action| component it uses
        self.next = 0

    def reset(self) -> None:
        self.next = 0

    def act(self, obs: np.ndarray) -> np.ndarray:
        p, v = np.asarray(obs[:2], dtype=np.float64), np.asarray(obs[2:4], dtype=np.float64)
        last = len(self.targets) - 1
        while self.next < last and np.linalg.norm(self.targets[self.next] - p) < PASS_RADIUS:
            self.next += 1
        error = self.targets[self.next] - p
        damping = KD * v if self.next == last else 0.0
        return np.clip(KP * error - damping, -self.force, self.force)


def rollout(env, expert: WaypointExpert, seed: int) -> dict[str, np.ndarray | float | bool]:
    """One episode of `expert` in `env` (a registered PointMaze id, TimeLimit included)."""
    obs, _ = env.reset(seed=seed)
    expert.reset()
    states, actions, rewards = [obs], [], []
    info: dict = {}
    done = False
    while not done:
        a = expert.act(obs)
        obs, r, term, trunc, info = env.step(a)
        states.append(obs)
        actions.append(a)
        rewards.append(r)
        done = term or trunc
    return {
        "obs": np.asarray(states),
        "acts": np.asarray(actions),
        "rews": np.asarray(rewards),
        "return": float(np.sum(rewards)),
        "success": bool(info["is_success"]),
        "distance": float(info["distance"]),
    }
