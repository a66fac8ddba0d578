"""Scoring a PointMaze IRL job's policy for the learning bars (docs/algorithms.md §7):
PointMaze returns are negative, so the bar is the normalized score
(R - R_random) / (R_expert - R_random), with success = ending inside the goal disc.

`best_on_fresh_seeds` re-evaluates the job's best checkpoint (the one `collect`,
`stirl transfer` and `stirl plot-maze` use by default) in-process on episodes with
seeds the job never used, which takes the selection out of its best evaluation."""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import stirl_worker  # noqa: F401  (registers the stirl/PointMaze* envs)
from stirl_worker.policy import load_actor

FRESH_SEEDS = range(10_000, 10_010)


def final_evaluation(run: Path) -> dict[str, float]:
    """The `eval/*` values of the job's last evaluation."""
    logged = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    last = max(r["step"] for r in logged if r["tag"] == "eval/return")
    return {r["tag"]: r["value"] for r in logged if r["tag"].startswith("eval/") and r["step"] == last}


def deterministic_rollouts(checkpoint: Path, env_id: str = "stirl/PointMaze-v0") -> tuple[float, float]:
    """Mean return and success rate of the checkpoint's deterministic policy (the tanh
    of the mean) on episodes seeded with FRESH_SEEDS."""
    actor = load_actor((checkpoint / "policy.safetensors").read_bytes())
    env = gym.make(env_id)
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


def best_on_fresh_seeds(data_dir: Path, job_id: str, dataset_id: str) -> dict[str, float | str]:
    """The best checkpoint's return, normalized score and success rate on fresh seeds.
    R_random is the job's own (measured at its start, kept in resume.json), R_expert
    the dataset's mean return, as in the job's `eval/normalized_score`."""
    checkpoints = data_dir / "runs" / job_id / "checkpoints"
    best = checkpoints / (checkpoints / "best.txt").read_text().strip()
    r_random = float(np.mean(json.loads((best / "resume.json").read_text())["random_returns"]))
    r_expert = json.loads((data_dir / "datasets" / f"{dataset_id}.json").read_text())["mean_return"]
    mean_return, success = deterministic_rollouts(best)
    return {
        "checkpoint": best.name,
        "return": mean_return,
        "normalized_score": (mean_return - r_random) / (r_expert - r_random),
        "success_rate": success,
        "random_return": r_random,
        "expert_return": r_expert,
    }
