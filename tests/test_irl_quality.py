"""Issue 3's learning bar in CI: ST-IRL-WC on stirl/PointMaze-v0 from 1 expert
trajectory. The pipeline is the examples', through the real server and 2 real
workers: the SAC expert (examples/sac/point_maze_expert.toml, seed 3, 30 000 env
steps), 1 deterministic trajectory (examples/collect/point_maze.toml), then ST-IRL
(examples/irl/point_maze_st_irl.toml, seed 0, 250 iterations of 500 SAC steps).

Bars (ALGORITHMS.md §7; PointMaze returns are negative, so the normalized score
replaces the plain ratio):
- the final deterministic evaluation has a normalized score >= 0.8;
- the job's best checkpoint (the one `collect`, `stirl transfer` and
  `stirl plot-maze` use by default), evaluated again here on 10 fresh episodes with
  seeds the job never used, has a normalized score >= 0.8 and reaches the goal in
  >= 80 % of them. The fresh episodes take the selection out of the best
  evaluation.
README "ST-IRL on PointMaze" has the measurements behind the settings."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
from conftest import EXAMPLES, connected_workers, wait_final, wait_for
from test_irl_pipeline import expert_dataset, submit

import stirl_worker  # noqa: F401  (registers stirl/PointMaze-v0)
from stirl_worker.policy import load_actor
from stirl_worker.proto.stirl.v1 import jobs_pb2

SCORE_BAR = 0.8
SUCCESS_BAR = 0.8
FRESH_SEEDS = range(10_000, 10_010)


def fresh_evaluation(checkpoint) -> tuple[float, float]:
    """Mean return and success rate of the checkpoint's deterministic policy (the tanh of
    the mean), in-process, on episodes seeded with FRESH_SEEDS."""
    actor = load_actor((checkpoint / "policy.safetensors").read_bytes())
    env = gym.make("stirl/PointMaze-v0")
    returns, successes = [], []
    for seed in FRESH_SEEDS:
        obs, _ = env.reset(seed=seed)
        total, done, info = 0.0, False, {}
        while not done:
            obs, reward, terminated, truncated, info = env.step(actor.deterministic(obs[None])[0])
            total += reward
            done = terminated or truncated
        returns.append(total)
        successes.append(bool(info["is_success"]))
    return float(np.mean(returns)), float(np.mean(successes))


def test_st_irl_reaches_the_expert_on_point_maze_from_one_trajectory(server, start_worker, tmp_path):
    start_worker("w0")
    start_worker("w1")
    wait_for(lambda: connected_workers(server) == 2, 60, "2 workers to connect")
    expert, dataset = expert_dataset(server, tmp_path)
    spec = tmp_path / "irl.toml"
    spec.write_text((EXAMPLES / "irl" / "point_maze_st_irl.toml").read_text().replace("DATASET_ID", dataset))
    job = wait_final(server, submit(server, spec), 2400)
    assert job.state == jobs_pb2.JOB_STATE_SUCCEEDED, job.reason

    run = server.data_dir / "runs" / job.id
    logged = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    last_step = max(r["step"] for r in logged if r["tag"] == "eval/normalized_score")
    final = {r["tag"]: r["value"] for r in logged if r["tag"].startswith("eval/") and r["step"] == last_step}

    best = run / "checkpoints" / (run / "checkpoints" / "best.txt").read_text().strip()
    r_random = float(np.mean(json.loads((best / "resume.json").read_text())["random_returns"]))
    r_expert = json.loads((server.data_dir / "datasets" / f"{dataset}.json").read_text())["mean_return"]
    fresh_return, fresh_success = fresh_evaluation(best)
    fresh_score = (fresh_return - r_random) / (r_expert - r_random)
    print(json.dumps({"expert_eval_return": expert.progress.eval_return, "expert_trajectory_return": r_expert,
                      "random_return": r_random, "final_eval": final, "best_checkpoint": best.name,
                      "best_fresh": {"return": fresh_return, "normalized_score": fresh_score, "success_rate": fresh_success}}))
    missed = []
    if final["eval/normalized_score"] < SCORE_BAR:
        missed.append(f"final evaluation: normalized score {final['eval/normalized_score']:.2f} < {SCORE_BAR}")
    if fresh_score < SCORE_BAR or fresh_success < SUCCESS_BAR:
        missed.append(f"best checkpoint {best.name} on fresh seeds: normalized score {fresh_score:.2f}, success {fresh_success:.0%}")
    assert not missed, missed
