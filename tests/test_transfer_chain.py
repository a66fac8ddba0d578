"""The whole reward-transfer chain as a user runs it: the shipped expert trajectory
(examples/demo/point_maze_expert.npz, the scripted waypoint expert) → ST-IRL on
stirl/PointMaze-v0 → SAC from scratch on the frozen learned reward in
stirl/PointMazeI-v0, whose inner wall moved down to h = 1/3, beside a random policy. It
runs `stirl study --skip-true-reward` as a real process (embedded server, 2 worker
processes) with one seed and that one variant.

It runs in CI. It transfers into I rather than II because II's route meets the goal
along the learned reward's flattest flank, where policies come to rest nearer the disc's
edge (docs/measurements.md, "Where the transfer policy comes to rest: I against II").
How often it passed, in I and before in II: docs/testing.md, "Learning checks in CI".

Budget and seed: seed 0; ST-IRL `IRL_ITERATIONS` iterations of 500 SAC steps
(examples/demo/point_maze_st_irl.toml otherwise); the transfer learner
`TRANSFER_STEPS` env steps (examples/demo/point_maze_transfer.toml otherwise).
Bars, on each job's final deterministic evaluation (10 episodes): the transfer
policy ends in the goal disc in >= 80 % of the episodes, the random policy in
< 20 %."""

from __future__ import annotations

import json

from conftest import study_report

VARIANT = "stirl/PointMazeI-v0"
IRL_ITERATIONS = 100
TRANSFER_STEPS = 30_000
TRANSFER_BAR = 0.8
RANDOM_BAR = 0.2


def test_a_reward_learned_on_the_original_maze_transfers_to_a_moved_wall(tmp_path):
    args = ("--seeds", "1", "--variants", VARIANT, "--irl-iterations", str(IRL_ITERATIONS), "--transfer-steps", str(TRANSFER_STEPS), "--skip-true-reward")
    report = study_report(tmp_path, *args, timeout=1500)
    [[row]] = report["per_seed"]
    print(json.dumps({"transfer": row["transfer"], "random": row["random"]}))
    assert row["env"] == VARIANT
    assert row["random"]["success_rate"] < RANDOM_BAR, row
    assert row["transfer"]["success_rate"] >= TRANSFER_BAR, row
