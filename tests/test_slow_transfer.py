"""Slow acceptance checks of the PointMaze pipeline: ST-IRL on stirl/PointMaze-v0
from 1 expert trajectory (the IRL bar), and that reward transferred to
stirl/PointMazeIV-v0, the wall anchored on the other side (ALGORITHMS.md §9.1).

Budget and seeds, all from the examples, 2 workers: the expert 40 000 env steps
(examples/sac/point_maze_expert.toml), 1 deterministic trajectory
(examples/collect/point_maze.toml), ST-IRL 600 iterations of 500 SAC steps
(examples/irl/point_maze_st_irl.toml), then SAC for 30 000 env steps on the frozen
reward (examples/transfer/point_maze_iv.toml). Bars: the ST-IRL job's best
checkpoint, evaluated again on 10 fresh seeds (tests/point_maze_eval.py), has a
normalized score >= 0.8 and reaches the goal in >= 80 % of the episodes (issue 3's
bar); the transfer policy reaches it in >= 80 %; a uniformly
random policy in < 20 %. Both bars are checked after every figure is printed.
Run with `scripts/test.sh --slow -k transfer`. README "Slow checks" has the
figures of the last run."""

from __future__ import annotations

import json

import pytest
from conftest import EXAMPLES, cli, connected_workers, wait_final, wait_for
from point_maze_eval import best_on_fresh_seeds, final_evaluation
from test_irl_pipeline import expert_dataset, submit

from stirl_worker.proto.stirl.v1 import jobs_pb2

IRL_SCORE_BAR = 0.8
IRL_SUCCESS_BAR = 0.8
TRANSFER_SUCCESS_BAR = 0.8
RANDOM_SUCCESS_BAR = 0.2


def finished(server, path, timeout: float) -> jobs_pb2.Job:
    job = wait_final(server, submit(server, path), timeout)
    assert job.state == jobs_pb2.JOB_STATE_SUCCEEDED, job.reason
    return job


@pytest.mark.slow
def test_st_irl_learns_point_maze_and_its_reward_transfers_to_the_mirrored_wall(server, start_worker, tmp_path):
    start_worker("w0")
    start_worker("w1")
    wait_for(lambda: connected_workers(server) == 2, 60, "2 workers to connect")

    expert, dataset = expert_dataset(server, tmp_path)
    irl = tmp_path / "irl.toml"
    irl.write_text((EXAMPLES / "irl" / "point_maze_st_irl.toml").read_text().replace("DATASET_ID", dataset))
    reward_job = finished(server, irl, 2400)
    final_eval = final_evaluation(server.data_dir / "runs" / reward_job.id)
    best = best_on_fresh_seeds(server.data_dir, reward_job.id, dataset)

    report = tmp_path / "transfer.json"
    out = cli(server, "transfer", reward_job.id, "--envs", "stirl/PointMazeIV-v0", "--json", str(report), timeout=3600)
    print(out.stdout)
    assert out.returncode == 0, out.stderr
    row = json.loads(report.read_text())[0]
    print(json.dumps({"expert_success": expert.progress.eval_success_rate, "irl_final_eval": final_eval, "irl_best_on_fresh_seeds": best, **row}))
    assert row["random"]["success_rate"] < RANDOM_SUCCESS_BAR, row
    missed = []
    if best["normalized_score"] < IRL_SCORE_BAR or best["success_rate"] < IRL_SUCCESS_BAR:
        missed.append(f"ST-IRL on PointMaze-v0, best checkpoint on fresh seeds: {best} (bars {IRL_SCORE_BAR}, {IRL_SUCCESS_BAR})")
    if row["transfer"]["success_rate"] < TRANSFER_SUCCESS_BAR:
        missed.append(f"transfer to PointMazeIV-v0: success {row['transfer']['success_rate']} (bar {TRANSFER_SUCCESS_BAR})")
    assert not missed, missed
