"""`stirl datasets import`: (N, T, d) states from .npy/.npz are checked against the env
through a real worker, and a refused file leaves nothing behind."""

from __future__ import annotations

import numpy as np
from conftest import cli, connected_workers, wait_for


def test_import_checks_width_nan_and_emptiness_and_stores_nothing_on_error(server, start_worker, tmp_path):
    start_worker("w0")
    wait_for(lambda: connected_workers(server) == 1, 60, "the worker to connect")

    good = tmp_path / "states.npy"
    np.save(good, np.random.default_rng(0).normal(size=(3, 100, 4)))
    out = cli(server, "datasets", "import", str(good), "--env", "stirl/PointMaze-v0")
    assert out.returncode == 0, out.stderr
    dataset_id = out.stdout.split()[0]
    assert "3 episodes x 100 steps of stirl/PointMaze-v0" in out.stdout
    stored = np.load(server.data_dir / "datasets" / f"{dataset_id}.npz")["obs"]
    assert stored.shape == (3, 100, 4) and stored.dtype == np.float32

    packed = tmp_path / "states.npz"
    np.savez(packed, obs=np.zeros((2, 50, 4), np.float32), returns=np.array([-20.0, -30.0]))
    out = cli(server, "datasets", "import", str(packed), "--env", "stirl/PointMaze-v0")
    assert out.returncode == 0, out.stderr
    shown = cli(server, "datasets", "show", out.stdout.split()[0]).stdout
    assert "mean return  -25.00" in shown, shown

    before = sorted(p.name for p in (server.data_dir / "datasets").iterdir())
    wide = tmp_path / "wide.npy"
    np.save(wide, np.zeros((2, 10, 5), np.float32))
    nan = tmp_path / "nan.npy"
    bad = np.zeros((2, 10, 4), np.float32)
    bad[1, 7, 2] = np.nan
    np.save(nan, bad)
    empty = tmp_path / "empty.npy"
    np.save(empty, np.zeros((0, 10, 4), np.float32))
    short_returns = tmp_path / "short_returns.npz"
    np.savez(short_returns, obs=np.zeros((2, 10, 4), np.float32), returns=np.array([-20.0]))
    nan_returns = tmp_path / "nan_returns.npz"
    np.savez(nan_returns, obs=np.zeros((2, 10, 4), np.float32), returns=np.array([-20.0, np.nan]))
    for path, env, message in [
        (wide, "stirl/PointMaze-v0", "invalid dataset: dataset observation width 5 does not match stirl/PointMaze-v0's obs_dim 4"),
        (nan, "stirl/PointMaze-v0", "invalid dataset: dataset holds a non-finite value (NaN or inf) in `obs` at episode 1, step 7"),
        (empty, "stirl/PointMaze-v0", "invalid dataset: dataset is empty: `obs` holds no values"),
        (short_returns, "stirl/PointMaze-v0", "invalid dataset: dataset array `returns` has the wrong shape: 1 values for 2 episodes of `obs`"),
        (nan_returns, "stirl/PointMaze-v0", "invalid dataset: dataset array `returns` has the wrong shape: episode 1's return is NaN or inf"),
        (good, "NoSuchEnv-v0", "invalid dataset: env: no connected worker can make `NoSuchEnv-v0`"),
    ]:
        out = cli(server, "datasets", "import", str(path), "--env", env)
        assert out.returncode == 1 and message in out.stderr, out.stderr
    assert sorted(p.name for p in (server.data_dir / "datasets").iterdir()) == before
    listed = cli(server, "datasets", "list").stdout
    assert listed.count("imported from") == 2
    assert server.alive()
