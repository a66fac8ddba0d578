"""Checkpoints of real jobs, loaded by the client, against the server's own numbers.

Rewards: the server prints r_θ values in two places, both computed with its own
RewardNet and ObsNorm code (client/src/reward_net.rs, linked from the server crate):
`stirl plot-maze --reward-heatmap` prints the minimum and maximum of r_θ over a 100×100
grid of (x, y, 0, 0), and `stirl reward-report` prints the Pearson and Spearman
correlations of r_θ(s_{t+1}) with the true rewards of the states in two collect
datasets, which the test reads from the server's data folder. Both print 4 decimals,
so `load_reward` must agree to within half of the last digit on each.

The trained checkpoint has obs_norm, the tanh bound and `inputs`. To cover the other
branches with the server's own code too, a second checkpoint folder of the same job is
rewritten in place, as a user's edited checkpoint would be: clamp bound, no obs_norm,
no inputs (fc1 widened to all 4 coordinates), and fc3 scaled up so that r_θ reaches
past ±10, where the two bounds differ.

Policies: the actor of an InvertedPendulum-v5 checkpoint acts as the worker's own
actor, and replaying the server's final evaluation episodes with `predict` gives the
return the server logged."""

from __future__ import annotations

import json
import re

import gymnasium as gym
import numpy as np
import pytest
from safetensors.numpy import load_file, save_file

import stirl
from stirl.wrappers import ORIGINAL_REWARD_KEY, LearnedReward

worker_policy = pytest.importorskip("stirl_worker.policy")  # also registers stirl/PointMaze*

# plot-maze's grid (client/src/maze.rs Heat::centres): cell centres of the unit square.
GRID = (np.arange(100) + 0.5) / 100
HALF_DIGIT = 0.5e-4 + 2e-6  # 4 printed decimals, plus float32 rounding


def checkpoint_dir(server, job_id: str, folder: str):
    return server.data_dir / "runs" / job_id / "checkpoints" / folder


def folders(server, job_id: str) -> list[str]:
    root = server.data_dir / "runs" / job_id / "checkpoints"
    return sorted(p.name for p in root.glob("step-*") if (p / "reward.safetensors").exists())


def heat_range(server, reference: str, tmp_path) -> tuple[float, float]:
    out = server.cli(
        "plot-maze",
        reference,
        "--reward-heatmap",
        "--episodes",
        "1",
        "--output",
        str(tmp_path / "maze.png"),
    )
    assert out.returncode == 0, out.stderr
    m = re.search(r"reward +r_θ\(x, y, 0, 0\) on a 100x100 grid: min (\S+), max (\S+) ", out.stdout)
    assert m, out.stdout
    return float(m.group(1)), float(m.group(2))


def ranks(x: np.ndarray) -> np.ndarray:
    """1-based ranks, ties averaged (reward_report.rs `ranks`)."""
    order = np.argsort(x, kind="stable")
    r = np.empty(len(x))
    r[order] = np.arange(1, len(x) + 1)
    for v in np.unique(x):
        r[x == v] = r[x == v].mean()
    return r


def report(server, job_id: str, folder: str, tmp_path) -> list[tuple[str, float, float]]:
    """`stirl reward-report` on one checkpoint: (dataset, Pearson, Spearman) per row."""
    out = server.cli(
        "reward-report",
        job_id,
        "--checkpoint",
        folder,
        "--episodes",
        "2",
        "--output",
        str(tmp_path / "report.png"),
    )
    assert out.returncode == 0, out.stderr
    rows = re.findall(
        r"^(?:random|final) policy +j-\S+ +(d-\S+) +\d+ +(\S+) +(\S+)$", out.stdout, re.M
    )
    assert len(rows) == 2, out.stdout
    return [(d, float(p), float(s)) for d, p, s in rows]


def grid_states() -> np.ndarray:
    x, y = np.meshgrid(GRID, GRID)
    return np.stack([x.ravel(), y.ravel(), np.zeros(x.size), np.zeros(x.size)], axis=1).astype(
        np.float32
    )


def unbounded(tensors: dict[str, np.ndarray], states: np.ndarray) -> np.ndarray:
    """The reward net's output before the bound, for a net on all coordinates."""
    h = states @ tensors["fc1.weight"].T + tensors["fc1.bias"]
    h = np.maximum(h @ tensors["fc2.weight"].T + tensors["fc2.bias"], 0.0)
    return (h @ tensors["fc3.weight"].T + tensors["fc3.bias"])[:, 0]


def check_against_the_server(
    server, reward: stirl.RewardFunction, job_id: str, folder: str, tmp_path
):
    values = reward(grid_states())
    low, high = heat_range(server, f"{job_id}/{folder}", tmp_path)
    assert abs(values.min() - low) <= HALF_DIGIT and abs(values.max() - high) <= HALF_DIGIT, (
        values.min(),
        values.max(),
        low,
        high,
    )
    for dataset, pearson, spearman in report(server, job_id, folder, tmp_path):
        data = np.load(server.data_dir / "datasets" / f"{dataset}.npz")
        # Every step before absorption, r_θ(s_{t+1}) against r_t (`--pairing next`).
        steps = [
            (i, t) for i in range(len(data["lengths"])) for t in range(int(data["lengths"][i]))
        ]
        learned = reward(np.stack([data["obs"][i, t + 1] for i, t in steps])).astype(np.float64)
        truth = np.array([data["rews"][i, t] for i, t in steps], dtype=np.float64)
        assert abs(np.corrcoef(learned, truth)[0, 1] - pearson) <= HALF_DIGIT, dataset
        assert abs(np.corrcoef(ranks(learned), ranks(truth))[0, 1] - spearman) <= HALF_DIGIT, (
            dataset
        )
    return values


def test_the_trained_reward_scores_as_the_server_scores_it(client, server, irl_job, tmp_path):
    best = client.read(irl_job, "checkpoints/best.txt").decode().strip()
    reward = stirl.load_reward(irl_job.id, client=client)
    assert (reward.bound, reward.inputs, reward.norm is not None) == ("tanh", [0, 1], True)
    # The same function as from the folder on disk.
    local = stirl.load_reward(checkpoint_dir(server, irl_job.id, best))
    states = np.random.default_rng(0).uniform(-1, 1, size=(1000, 4))
    np.testing.assert_array_equal(reward(states), local(states))
    values = check_against_the_server(server, reward, irl_job.id, best, tmp_path)
    # The check tells the bounds apart: inside ±10 the clamp is the identity, and at the
    # grid's extremes the net's unbounded output differs from 10·tanh(x/10) by more
    # than the printed digits.
    extreme = values[np.argmax(np.abs(values))]
    unbounded_extreme = 10 * np.arctanh(extreme / 10)
    print(f"r_θ on the grid: {values.min():.4f} to {values.max():.4f}")
    print(f"its extreme {extreme:.4f} is {unbounded_extreme:.4f} before the bound")
    assert abs(unbounded_extreme - extreme) > 10 * HALF_DIGIT


def test_a_clamped_unnormalised_reward_on_every_coordinate_scores_as_the_server_scores_it(
    client, server, irl_job, tmp_path
):
    best = client.read(irl_job, "checkpoints/best.txt").decode().strip()
    other = next(f for f in folders(server, irl_job.id) if f != best)
    folder = checkpoint_dir(server, irl_job.id, other)
    manifest = json.loads((folder / "manifest.json").read_text())
    inputs = manifest["reward"].pop("inputs")
    manifest["reward"].pop("obs_norm")
    manifest["reward"]["bound"] = "clamp"
    (folder / "manifest.json").write_text(json.dumps(manifest))
    tensors = load_file(str(folder / "reward.safetensors"))
    wide = (
        np.random.default_rng(1).normal(size=(tensors["fc1.weight"].shape[0], 4)).astype(np.float32)
    )
    wide[:, inputs] = tensors["fc1.weight"]
    tensors["fc1.weight"] = wide
    # Scaled so that a quarter of the grid lies past ±10: clamped there, not elsewhere.
    scale = np.float32(10.0 / np.quantile(np.abs(unbounded(tensors, grid_states())), 0.75))
    tensors["fc3.weight"] *= scale
    tensors["fc3.bias"] *= scale
    save_file(tensors, str(folder / "reward.safetensors"))

    reward = stirl.load_reward(f"{irl_job.id}/{other}", client=client)
    assert (reward.bound, reward.inputs, reward.norm) == ("clamp", None, None)
    values = check_against_the_server(server, reward, irl_job.id, other, tmp_path)
    inside = np.mean(np.abs(values) < 10.0)
    print(f"clamped r_θ on the grid: {values.min():.4f} to {values.max():.4f}")
    print(f"{inside:.0%} of the grid inside ±10")
    assert 0.5 < inside < 0.9, "the grid reaches the clamp, and mostly stays inside it"


def test_the_policy_acts_as_the_worker_s_and_replays_the_server_s_evaluation(client, rl_job):
    job, _ = rl_job
    env = gym.make("InvertedPendulum-v5")
    policy = stirl.load_policy(job.id, action_space=env.action_space, client=client)
    best = client.read(job, "checkpoints/best.txt").decode().strip()
    weights = client.read(job, f"checkpoints/{best}/policy.safetensors")
    actor = worker_policy.load_actor(weights)
    obs = np.random.default_rng(2).normal(size=(64, 4))
    np.testing.assert_array_equal(
        stirl.load_policy(job.id, client=client).predict(obs)[0], actor.deterministic(obs)
    )

    # The job's one evaluation was its first rollout request: seeds seed + 10_001_000 + k
    # (server/src/learn/learner.rs, request_rollout), k < eval.episodes, as the worker
    # resets them (worker-py tasks.run_eval).
    manifest = json.loads(client.read(job, f"checkpoints/{best}/manifest.json"))
    base = job.spec.seed + 10_000_000 + 1_000
    returns = []
    for k in range(job.spec.eval.episodes):
        obs, _ = env.reset(seed=base + k)
        total, done = 0.0, False
        while not done:
            action, _ = policy.predict(obs)
            obs, r, terminated, truncated, _ = env.step(action)
            total, done = total + float(r), terminated or truncated
        returns.append(total)
    print(f"server eval return {manifest['eval_return']}, replayed {np.mean(returns)} ({returns})")
    assert np.mean(returns) == pytest.approx(manifest["eval_return"], abs=1.0)


def test_learned_reward_wraps_a_pointmaze_variant(client, irl_job):
    reward = stirl.load_reward(irl_job.id, client=client)
    wrapped = LearnedReward(gym.make("stirl/PointMazeI-v0"), reward)
    plain = gym.make("stirl/PointMazeI-v0")
    obs, _ = wrapped.reset(seed=5)
    plain.reset(seed=5)
    steps = 0
    for a in np.random.default_rng(3).uniform(-1, 1, size=(100, 2)):
        obs, r, terminated, truncated, info = wrapped.step(a)
        steps += 1
        _, true_r, *_ = plain.step(a)
        assert r == pytest.approx(float(reward(obs)), abs=0) and info[ORIGINAL_REWARD_KEY] == true_r
        assert r != true_r
        if terminated or truncated:
            break
    assert steps == 100 and truncated, "PointMaze episodes last 100 steps"
