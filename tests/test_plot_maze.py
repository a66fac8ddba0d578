"""`stirl plot-maze` (the paper's Fig. 9): the Rust table of maze layouts against the Python
env's, then the picture of a tiny PointMaze SAC job's rollouts and of a smoke IRL job's
rollouts over its learned reward, through the real server and a real worker. The pictures are
checked for existing, decoding and having the expected size; the rollouts' success count
against the collect job's dataset."""

from __future__ import annotations

import json
import math
import re

from stirl.v1 import jobs_pb2
from stirl_worker.envs_custom.layouts import MAZE_VARIANTS

from conftest import cli, connected_workers, wait_final, wait_for
from test_analysis import TINY_SAC, png_size, tiny_irl_spec
from test_irl_pipeline import collect_dataset, submit

MAZE_PNG = (1000, 840)


def same(a, b, where: str = "") -> None:
    """`a == b`, with floats compared to 1e-12 and the path to the first difference named."""
    if isinstance(a, dict) and isinstance(b, dict):
        assert set(a) == set(b), f"{where}: keys {sorted(a)} != {sorted(b)}"
        for k in a:
            same(a[k], b[k], f"{where}.{k}")
    elif isinstance(a, list) and isinstance(b, list):
        assert len(a) == len(b), f"{where}: {a} != {b}"
        for i, (x, y) in enumerate(zip(a, b)):
            same(x, y, f"{where}[{i}]")
    elif isinstance(a, (int, float)) and isinstance(b, (int, float)) and not isinstance(a, bool):
        assert math.isclose(a, b, rel_tol=0, abs_tol=1e-12), f"{where}: {a} != {b}"
    else:
        assert a == b, f"{where}: {a!r} != {b!r}"


def test_the_rust_layouts_are_the_python_envs():
    out = cli(None, "plot-maze", "--print-layouts")
    assert out.returncode == 0, out.stderr
    python = json.loads(json.dumps({env: layout.to_dict() for env, layout in MAZE_VARIANTS.items()}))
    same(json.loads(out.stdout), python, "layouts")


def job_count(server) -> int:
    return len(server.jobs.ListJobs(jobs_pb2.ListJobsRequest()).jobs)


def distinct_colours(path) -> int:
    from PIL import Image

    with Image.open(path) as im:
        return len(im.convert("RGB").getcolors(maxcolors=1 << 24))


def plot(server, tmp_path, target: str, *args: str, episodes: int = 3):
    """Runs plot-maze; returns (its stdout, the PNG, the collect job's dataset)."""
    png = tmp_path / f"{'_'.join([target.replace('/', '_'), *args])}.png"
    before = job_count(server)
    out = cli(server, "plot-maze", target, "--episodes", str(episodes), "--output", str(png), *args, timeout=240)
    assert out.returncode == 0, out.stdout + out.stderr
    assert job_count(server) == before + 1, "one collect job"
    assert png_size(png) == MAZE_PNG
    collect = re.search(r"collect job (j-\S+), dataset (d-\S+)\)", out.stdout)
    assert collect, out.stdout
    dataset = server.jobs.GetDataset(jobs_pb2.GetDatasetRequest(id=collect.group(2)))
    assert dataset.episodes == episodes and dataset.horizon == 100, dataset
    reached = re.search(r"success   (\d+)/(\d+) end inside the goal disc \(radius 0.1\)", out.stdout)
    assert reached and int(reached.group(2)) == episodes, out.stdout
    # The success count drawn is the env's own (`info["is_success"]` at the last step).
    assert dataset.HasField("success_rate") and math.isclose(int(reached.group(1)) / episodes, dataset.success_rate), (out.stdout, dataset)
    return out.stdout, png, dataset


def test_plot_maze_draws_sac_and_irl_rollouts(server, start_worker, tmp_path):
    start_worker("w0")
    wait_for(lambda: connected_workers(server) == 1, 60, "the worker to connect")
    spec = tmp_path / "tiny.toml"
    spec.write_text(TINY_SAC)
    sac = wait_final(server, submit(server, spec), 300)
    assert sac.state == jobs_pb2.JOB_STATE_SUCCEEDED, sac.reason
    best = (server.data_dir / "runs" / sac.id / "checkpoints" / "best.txt").read_text().strip()

    # Refusals come before anything is submitted.
    hopper = tmp_path / "hopper.toml"
    hopper.write_text('kind = "rl"\nenv = "Hopper-v5"\ntotal_env_steps = 20000\n')
    hopper_id = submit(server, hopper)
    assert cli(server, "cancel", hopper_id).returncode == 0
    before = job_count(server)
    for args, message in [
        ([hopper_id], f"plot-maze draws stirl/PointMaze* envs; job {hopper_id} is on Hopper-v5"),
        ([sac.id, "--reward-heatmap"], f"--reward-heatmap draws the learned reward of an irl job; job {sac.id} is a `rl` job"),
        ([f"{sac.id}/step-0000000001"], f"job {sac.id} has no checkpoint `step-0000000001` with a policy (it has: "),
        ([sac.id, "--episodes", "0"], "--episodes must be at least 1"),
    ]:
        out = cli(server, "plot-maze", *args, "--output", str(tmp_path / "refused.png"))
        assert out.returncode == 1 and message in out.stderr, (args, out.stderr)
    assert job_count(server) == before and not (tmp_path / "refused.png").exists()

    # The best checkpoint by default, deterministic; a named folder, sampled.
    stdout, plain, _ = plot(server, tmp_path, sac.id)
    assert f"checkpoint {best}" in stdout and "3 deterministic" in stdout, stdout
    newest = sorted(p.name for p in (server.data_dir / "runs" / sac.id / "checkpoints").glob("step-*"))[-1]
    stdout, _, dataset = plot(server, tmp_path, f"{sac.id}/{newest}", "--stochastic", episodes=2)
    assert f"checkpoint {newest}" in stdout and "2 stochastic" in stdout, stdout
    assert dataset.source == f"job {sac.id} checkpoint {newest} (stochastic)", dataset.source

    # A smoke IRL job, and its rollouts over its learned reward.
    irl_spec = tmp_path / "irl.toml"
    irl_spec.write_text(tiny_irl_spec(collect_dataset(server, tmp_path, sac.id)))
    irl = wait_final(server, submit(server, irl_spec), 300)
    assert irl.state == jobs_pb2.JOB_STATE_SUCCEEDED, irl.reason
    stdout, heat, _ = plot(server, tmp_path, irl.id, "--reward-heatmap", episodes=2)
    grid = re.search(r"reward    r_θ\(x, y, 0, 0\) on a 100x100 grid: min (\S+), max (\S+) \(st-irl, iteration", stdout)
    assert grid and float(grid.group(1)) < float(grid.group(2)), stdout
    # The heat map adds many colours to the picture (the plain one has walls, floor, lines, text).
    assert distinct_colours(heat) > distinct_colours(plain) + 50
    assert server.alive()
