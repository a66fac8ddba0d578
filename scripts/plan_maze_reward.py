"""Where a perfect planner goes on a learned PointMaze reward, in every variant.

A transfer learner fails for one of two reasons: the reward's optimum is not in the goal
disc, or SAC does not find the optimum within its budget. This probe answers the first
question alone. It runs value iteration over a grid of positions at rest (one cell is one
full-force step, 0.0225; moves in the 8 directions or stay; a move into the wall keeps the
point where it is) with the reward r_θ(x, y, 0, 0) of the next cell and discount γ, then
follows the greedy path from the start for one episode (100 steps) and reports where it ends
(docs/measurements.md, "PointMaze transfer").

    python scripts/plan_maze_reward.py RUN_DIR/checkpoints/step-0000056200 [--gamma 0.97]
"""

from __future__ import annotations

import argparse
from collections.abc import Callable

import numpy as np
from stirl import load_reward
from stirl_worker.envs_custom.layouts import MAZE_VARIANTS, MazeLayout

STEP = 0.0225  # distance of one env step at full force (terminal speed 0.45 × dt 0.05)
MOVES = [(a, b) for a in (-1, 0, 1) for b in (-1, 0, 1)]


def free_cells(layout: MazeLayout, xs: np.ndarray) -> np.ndarray:
    """Grid cells where the point's centre may be: farther than its radius from the wall."""
    x, y = np.meshgrid(xs, xs, indexing="ij")
    x0, y0, x1, y1 = layout.wall
    dx = np.maximum(np.maximum(x0 - x, 0), x - x1)
    dy = np.maximum(np.maximum(y0 - y, 0), y - y1)
    return np.hypot(dx, dy) > layout.point_radius


def plan(reward: Callable[[np.ndarray], np.ndarray], layout: MazeLayout, gamma: float, horizon: int = 100) -> np.ndarray:
    """End position of the greedy path under the optimal values of `reward` in `layout`."""
    lo, hi = layout.point_radius, 1 - layout.point_radius
    xs = np.arange(lo, hi + 1e-9, STEP)
    n = len(xs)
    free = free_cells(layout, xs)
    x, y = np.meshgrid(xs, xs, indexing="ij")
    r = reward(np.stack([x, y, np.zeros_like(x), np.zeros_like(x)], -1).astype(np.float32))
    r = np.where(free, r, -np.inf)

    def shifted(a: np.ndarray, di: int, dj: int, fill) -> np.ndarray:
        return np.pad(a, 1, constant_values=fill)[1 + di : n + 1 + di, 1 + dj : n + 1 + dj]

    value = np.zeros((n, n))
    for _ in range(int(np.ceil(np.log(1e-6) / np.log(gamma)))):
        q = [np.where(shifted(free, a, b, False), shifted(r, a, b, -np.inf) + gamma * shifted(value, a, b, 0), r + gamma * value) for a, b in MOVES]
        value = np.where(free, np.max(q, axis=0), 0.0)

    def step(i: int, j: int, a: int, b: int) -> tuple[int, int]:
        ii, jj = i + a, j + b
        return (ii, jj) if 0 <= ii < n and 0 <= jj < n and free[ii, jj] else (i, j)

    i, j = (int(np.argmin(np.abs(xs - c))) for c in layout.start)
    for _ in range(horizon):
        i, j = max((step(i, j, a, b) for a, b in MOVES), key=lambda c: r[c] + gamma * value[c])
    return np.array([xs[i], xs[j]])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("checkpoint", help="a checkpoint folder with reward.safetensors and manifest.json")
    parser.add_argument("--gamma", type=float, default=0.97, help="discount (the transfer learners' γ)")
    args = parser.parse_args()
    reward = load_reward(args.checkpoint)
    for env_id, layout in MAZE_VARIANTS.items():
        end = plan(reward, layout, args.gamma)
        inside = np.linalg.norm(end - np.array(layout.goal)) <= layout.goal_radius
        print(f"{env_id:24s} plan ends at ({end[0]:.2f}, {end[1]:.2f}): {'in the goal disc' if inside else 'outside the goal'}")


if __name__ == "__main__":
    main()
