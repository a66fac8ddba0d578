"""Issue 3's success bar: ST-IRL-WC from one demonstration that ends at the goal
reaches the goal itself. The job is examples/irl/point_maze_st_irl.toml as it is
(600 iterations, seed 0) with 2 workers; the bar is a success rate >= 0.8 of the
job's best checkpoint (which ranks by success rate first, from 0.5) on 10 seeds it
was never evaluated on (tests/point_maze_eval.py).

The demonstration is the shipped one, examples/demo/point_maze_expert.npz, imported
as a user would import their own: a trajectory of this project's PointMaze SAC expert
(written by scripts/make_demo_dataset.sh, from a run before the example set
sac.noise_correlation, one of the few that hovered at the goal then). The file holds
states only, as f-IRL's expert data does, so the dataset has no return and the job
logs no normalized score.

A slow check (`scripts/test.sh --slow -k irl_success`): it isolates the IRL step on
a fixed demonstration; tests/test_crash_recovery.py holds CI to the same bar on the
whole pipeline, from an expert it trains. At the example's earlier critic.clip =
0.05 this test failed in a fresh-clone CI run (no successful evaluation in 350
iterations, the policy rode the top wall); README, "ST-IRL on PointMaze", has the
runs behind 0.2 and 600 iterations."""

from __future__ import annotations

import json

import pytest
from conftest import EXAMPLES, cli, connected_workers, wait_final, wait_for
from point_maze_eval import deterministic_rollouts
from test_irl_pipeline import submit

from stirl_worker.proto.stirl.v1 import jobs_pb2

DEMONSTRATION = EXAMPLES / "demo" / "point_maze_expert.npz"
IRL_EXAMPLE = EXAMPLES / "irl" / "point_maze_st_irl.toml"
SUCCESS_BAR = 0.8


@pytest.mark.slow
def test_st_irl_from_a_hovering_demonstration_reaches_the_goal(server, start_worker, tmp_path):
    start_worker("w0")
    start_worker("w1")
    wait_for(lambda: connected_workers(server) == 2, 60, "2 workers to connect")
    out = cli(server, "datasets", "import", "--env", "stirl/PointMaze-v0", str(DEMONSTRATION))
    assert out.returncode == 0, out.stderr
    dataset_id = out.stdout.split()[0]
    spec = tmp_path / "irl.toml"
    spec.write_text(IRL_EXAMPLE.read_text().replace("DATASET_ID", dataset_id))
    job = wait_final(server, submit(server, spec), 2400)
    assert job.state == jobs_pb2.JOB_STATE_SUCCEEDED, job.reason

    run = server.data_dir / "runs" / job.id
    logged = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    successes = [r["value"] for r in logged if r["tag"] == "eval/success_rate"]
    best = (run / "checkpoints" / "best.txt").read_text().strip()
    fresh_return, fresh_success = deterministic_rollouts(run / "checkpoints" / best)
    print(json.dumps({
        "evaluations": len(successes),
        "first_at_goal": next((i + 1 for i, v in enumerate(successes) if v >= SUCCESS_BAR), None),
        "at_goal_in_last_50": sum(v >= SUCCESS_BAR for v in successes[-50:]),
        "final_success_rate": successes[-1],
        "best_checkpoint": best, "best_on_fresh_seeds": {"return": fresh_return, "success_rate": fresh_success},
    }))
    assert fresh_success >= SUCCESS_BAR, (best, fresh_return, fresh_success)
