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


def test_a_compressed_npz_with_the_initial_state_is_aligned_with_its_actions(server, start_worker, tmp_path):
    """np.savez_compressed, and T + 1 observations beside T actions (imitation's and
    Minari's layout): the initial state is dropped, and the source line says so."""
    start_worker("w0")
    wait_for(lambda: connected_workers(server) == 1, 60, "the worker to connect")
    obs = np.random.default_rng(1).normal(size=(2, 11, 4)).astype(np.float32)
    with_initial = tmp_path / "with_initial.npz"
    np.savez_compressed(with_initial, obs=obs, acts=np.zeros((2, 10, 2), np.float32))
    out = cli(server, "datasets", "import", str(with_initial), "--env", "stirl/PointMaze-v0")
    assert out.returncode == 0, out.stderr
    dataset_id = out.stdout.split()[0]
    assert "2 episodes x 10 steps" in out.stdout, out.stdout
    stored = np.load(server.data_dir / "datasets" / f"{dataset_id}.npz")["obs"]
    np.testing.assert_array_equal(stored, obs[:, 1:])
    shown = cli(server, "datasets", "show", dataset_id).stdout
    assert "each episode's initial state dropped" in shown, shown

    same_length = tmp_path / "same_length.npz"
    np.savez_compressed(same_length, obs=obs[:, 1:], acts=np.zeros((2, 10, 2)))
    out = cli(server, "datasets", "import", str(same_length), "--env", "stirl/PointMaze-v0")
    assert out.returncode == 0 and "2 episodes x 10 steps" in out.stdout, out.stderr

    before = sorted(p.name for p in (server.data_dir / "datasets").iterdir())
    mismatched = tmp_path / "mismatched.npz"
    np.savez_compressed(mismatched, obs=obs, acts=np.zeros((2, 8, 2), np.float32))
    out = cli(server, "datasets", "import", str(mismatched), "--env", "stirl/PointMaze-v0")
    assert out.returncode == 1
    assert ("invalid dataset: dataset array `acts` has the wrong shape: 8 steps beside 11 states per episode of `obs`; expected T steps beside T or T + 1 states") in out.stderr, out.stderr
    assert sorted(p.name for p in (server.data_dir / "datasets").iterdir()) == before
