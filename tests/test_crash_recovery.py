"""Crash recovery: the server is SIGKILLed twice during an IRL job on PointMaze and
restarted on the same data folder; the job resumes from its newest checkpoint each
time, finishes with every IRL iteration and evaluation logged exactly once, and
still learns. The pipeline is a user's: the shipped demonstration
(examples/demo/point_maze_expert.npz, one trajectory of the scripted waypoint
expert, with its return) imported with `stirl datasets import`, then ST-IRL-WC as
examples/irl/point_maze_st_irl.toml as it is (100 iterations, seed 0), 2 workers.
The bar (docs/algorithms.md §7: PointMaze returns are negative, so the normalized
score is its "eval ratio"): the job's best checkpoint re-evaluated deterministically
on 10 seeds it never saw (tests/point_maze_eval.py) has a normalized score >= 0.8
and a success rate >= 0.8. docs/measurements.md has the runs behind the budget.
Also: SIGTERM checkpoints a running SAC job and exits within the deadline, and the
next start resumes it."""

from __future__ import annotations

import json
import re
import signal
import time
import tomllib
from collections import Counter

from stirl.v1 import jobs_pb2

from conftest import EXAMPLES, cli, connected_workers, get_job, read_jsonl, wait_final, wait_for
from point_maze_eval import best_on_fresh_seeds, final_evaluation
from specs import edit_spec
from test_irl_pipeline import submit

IRL_EXAMPLE = EXAMPLES / "irl" / "point_maze_st_irl.toml"
DEMONSTRATION = EXAMPLES / "demo" / "point_maze_expert.npz"
ITERATIONS = tomllib.loads(IRL_EXAMPLE.read_text())["irl"]["iterations"]
KILL_AFTER = (ITERATIONS // 4, 3 * ITERATIONS // 5)
# The best checkpoint is what a user takes away (collect, transfer and plot-maze
# use it). A run that does not learn ends near 0.4, under the wall.
SCORE_BAR = 0.8
SUCCESS_BAR = 0.8


def rows(server, job_id):
    return read_jsonl(server.data_dir / "runs" / job_id / "metrics.jsonl")


def iterations_logged(server, job_id) -> int:
    return sum(1 for r in rows(server, job_id) if r["tag"] == "irl/iteration")


def checkpoints(server, job_id) -> list[str]:
    folder = server.data_dir / "runs" / job_id / "checkpoints"
    return sorted(p.name for p in folder.glob("step-*") if (p / "resume.json").exists())


def test_an_irl_job_survives_two_server_kills_and_still_learns(server, start_worker, tmp_path):
    start_worker("w0")
    start_worker("w1")
    wait_for(lambda: connected_workers(server) == 2, 60, "2 workers to connect")
    out = cli(server, "datasets", "import", "--env", "stirl/PointMaze-v0", str(DEMONSTRATION))
    assert out.returncode == 0, out.stderr
    dataset = out.stdout.split()[0]

    irl_spec = tmp_path / "irl.toml"
    irl_spec.write_text(edit_spec(IRL_EXAMPLE, {"dataset": dataset}))
    job_id = submit(server, irl_spec)
    for kill, after in enumerate(KILL_AFTER, start=1):
        # Kill once a checkpoint past `after` iterations is on disk.
        wait_for(lambda: iterations_logged(server, job_id) >= after and checkpoints(server, job_id), 1200, f"iteration {after}")
        before = checkpoints(server, job_id)[-1]
        server.restart(signal.SIGKILL)
        # The job goes on between the listing and the kill, so it may resume from a
        # newer checkpoint than `before`, never from an older one.
        folder = re.escape(str(server.data_dir / "runs" / job_id / "checkpoints"))
        resumed = re.findall(rf"resuming from {folder}/(step-\d+)", server.log())
        assert len(resumed) == kill and resumed[-1] >= before, (before, resumed, server.log()[-3000:])
        wait_for(lambda: connected_workers(server) == 2, 60, f"the workers to reconnect after kill {kill}")

    job = wait_final(server, job_id, 1800)
    assert job.state == jobs_pb2.JOB_STATE_SUCCEEDED, job.reason
    assert job.progress.env_steps == job.progress.total_env_steps

    logged = rows(server, job_id)
    iterations = [r["value"] for r in logged if r["tag"] == "irl/iteration"]
    assert iterations == [float(i) for i in range(1, ITERATIONS + 1)], iterations
    for tag in ("irl/iteration", "eval/return", "irl/wasserstein", "losses/reward"):
        repeated = [s for s, n in Counter(r["step"] for r in logged if r["tag"] == tag).items() if n > 1]
        assert not repeated, f"{tag} logged twice at steps {repeated}"
    # One evaluation per iteration (the last is the final one), none repeated. An
    # evaluation out on a worker when the server dies is not asked for again, so each
    # kill may cost one. The normalized score needs R_random from the first start,
    # so every evaluation after the kills has one too.
    evals = sum(1 for r in logged if r["tag"] == "eval/return")
    assert ITERATIONS - 2 <= evals <= ITERATIONS, evals
    scores = [r for r in logged if r["tag"] == "eval/normalized_score"]
    assert len(scores) == evals
    assert len(list((server.data_dir / "runs" / job_id).glob("events.out.tfevents.*"))) == 1

    final = final_evaluation(server.data_dir / "runs" / job_id)
    best = best_on_fresh_seeds(server.data_dir, job_id, dataset)
    print(json.dumps({"kills_after_iterations": KILL_AFTER, "final_eval": final, "best_on_fresh_seeds": best}))
    assert best["normalized_score"] >= SCORE_BAR, best
    assert best["success_rate"] >= SUCCESS_BAR, best


def test_sigterm_checkpoints_and_the_next_start_resumes(server, start_worker, tmp_path):
    start_worker("w0")
    wait_for(lambda: connected_workers(server) == 1, 60, "the worker to connect")
    spec = tmp_path / "pendulum.toml"
    spec.write_text(edit_spec(EXAMPLES / "sac" / "inverted_pendulum.toml", {"total_env_steps": 8000}))
    job_id = submit(server, spec)
    wait_for(lambda: get_job(server, job_id).progress.env_steps >= 3000, 120, "3000 env steps")

    started = time.monotonic()
    code = server.restart(signal.SIGTERM)
    took = time.monotonic() - started
    assert code == 0
    assert took < 15, f"SIGTERM took {took:.1f} s (deadline 10 s + start)"
    saved = checkpoints(server, job_id)[-1]
    steps_saved = int(saved.removeprefix("step-"))
    assert steps_saved >= 3000
    assert f"resuming from {server.data_dir / 'runs' / job_id / 'checkpoints' / saved}" in server.log()

    job = wait_final(server, job_id, 300)
    assert job.state == jobs_pb2.JOB_STATE_SUCCEEDED, job.reason
    assert job.progress.env_steps == 8000
    resumed = json.loads((server.data_dir / "runs" / job_id / "checkpoints" / saved / "resume.json").read_text())
    assert resumed["steps"] == steps_saved and resumed["updates"] > 0
