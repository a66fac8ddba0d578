"""Minari and imitation folders imported into a real server through a real worker,
by `Client.datasets.import_` and by the Rust CLI: the stored states are the episodes'
own (the initial one dropped by the server, the short terminated ones padded), the
returns are theirs, and a wrong width is the server's refusal, with nothing stored."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import stirl
from formats_data import ENV, Rollout, imitation_folder, minari_folder, rollout
from stirl.formats import upload_name

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning", "ignore::DeprecationWarning")

NEEDS_CLIENT = (
    "is a Minari/imitation dataset folder; reading it needs the Python client: pip install "
    "'./client-py[minari]' (or [imitation]), or set STIRL_PYTHON to a Python that has it"
)


@pytest.fixture(scope="module")
def mixed() -> list[Rollout]:
    """Terminated after 5 and 3 steps, and truncated after 8 (formats_data.rollout)."""
    episodes = [rollout(0, "random", 1000), rollout(3, "random", 1000), rollout(0, "zero", 8)]
    assert [(len(e), e.terminated) for e in episodes] == [(5, True), (3, True), (8, False)]
    return episodes


def stored_states(episodes: list[Rollout], horizon: int) -> np.ndarray:
    """s_1..s_T of each episode, a short one's last state repeated: what the server keeps."""
    return np.stack(
        [np.concatenate([e.obs[1:], np.repeat(e.obs[-1:], horizon - len(e), 0)]) for e in episodes]
    ).astype(np.float32)


def check_stored(client: stirl.Client, dataset, episodes, horizon: int, tmp_path: Path):
    assert (dataset.env, dataset.episodes, dataset.horizon, dataset.obs_dim) == (
        ENV,
        len(episodes),
        horizon,
        4,
    )
    assert list(dataset.returns) == pytest.approx([e.rews.sum() for e in episodes])
    assert client.datasets.get(dataset.id).id == dataset.id
    path = client.datasets.download(dataset.id, tmp_path)
    assert path == tmp_path / f"{dataset.id}.npz"
    with np.load(path) as z:
        np.testing.assert_array_equal(z["obs"], stored_states(episodes, horizon))


def test_a_minari_folder_is_imported_and_its_states_come_back(client, worker, mixed, tmp_path):
    folder = minari_folder(tmp_path / "minari", "mixed", mixed)
    dataset = client.datasets.import_(folder, env=ENV)
    check_stored(client, dataset, mixed, 8, tmp_path)
    assert dataset.source == (
        "imported from mixed-v0.npz (T + 1 states beside T actions: each episode's initial "
        "state dropped)"
    )


def test_an_imitation_folder_is_imported_and_its_states_come_back(client, worker, mixed, tmp_path):
    folder = imitation_folder(tmp_path / "pendulum_demos", mixed)
    dataset = client.datasets.import_(folder, env=ENV)
    check_stored(client, dataset, mixed, 8, tmp_path)
    assert dataset.source.startswith("imported from pendulum_demos.npz ")

    # horizon= cuts every episode to 3 steps; the returns count those steps only.
    cut = client.datasets.import_(folder, env=ENV, horizon=3)
    assert (cut.episodes, cut.horizon) == (3, 3)
    assert list(cut.returns) == pytest.approx([e.rews[:3].sum() for e in mixed])
    with np.load(client.datasets.download(cut.id, tmp_path / "cut.npz")) as z:
        np.testing.assert_array_equal(
            z["obs"], np.stack([e.obs[1:4] for e in mixed]).astype(np.float32)
        )


@pytest.mark.parametrize("kind", ["minari", "imitation"])
def test_a_wrong_width_is_the_server_s_refusal_and_stores_nothing(client, worker, tmp_path, kind):
    rng = np.random.default_rng(0)
    wide = [
        Rollout(rng.normal(size=(7, 5)), np.zeros((6, 1), np.float32), np.ones(6), True, False)
        for _ in range(2)
    ]
    if kind == "minari":
        folder = minari_folder(tmp_path / "minari", "wide", wide, obs_width=5)
    else:
        folder = imitation_folder(tmp_path / "wide", wide)
    before = [d.id for d in client.datasets.list()]
    with pytest.raises(stirl.InvalidDataset) as e:
        client.datasets.import_(folder, env=ENV)
    assert str(e.value) == (
        "invalid dataset: dataset observation width 5 does not match "
        "InvertedPendulum-v5's obs_dim 4"
    )
    assert [d.id for d in client.datasets.list()] == before, "a refused import stored something"


def test_the_cli_converts_a_folder_through_the_python_client(
    server, client, worker, mixed, tmp_path, monkeypatch
):
    folder = minari_folder(tmp_path / "minari", "mixed", mixed)
    out = server.cli("datasets", "import", str(folder), "--env", ENV)
    assert out.returncode == 0, out.stderr
    assert out.stdout.endswith(f" (3 episodes x 8 steps of {ENV})\n"), out.stdout
    assert (
        f"minari/hdf5 dataset {folder}: 3 episodes, horizon 8, obs width 4, 2 padded" in out.stderr
    )
    dataset = client.datasets.get(out.stdout.split()[0])
    check_stored(client, dataset, mixed, 8, tmp_path)
    # The CLI imports under the name the Python converter gives the folder.
    assert dataset.source.startswith(f"imported from {upload_name(folder)} "), dataset.source

    out = server.cli("datasets", "import", str(folder), "--env", ENV, "--horizon", "4")
    assert out.returncode == 0 and "(3 episodes x 4 steps" in out.stdout, out.stderr

    # The converter's refusal comes through as it said it, and nothing is stored.
    before = [d.id for d in client.datasets.list()]
    short = [mixed[0], rollout(1, "zero", 2)]
    refused = minari_folder(tmp_path / "minari", "short", short)
    out = server.cli("datasets", "import", str(refused), "--env", ENV)
    assert out.returncode == 1
    assert out.stderr == (
        f"error: {refused}: episode 1 was truncated after 2 steps, shorter than the longest "
        "episode's 5; only terminated episodes are padded. Pass horizon=2 (--horizon 2) to cut "
        "every episode to 2 steps\n"
    )
    (tmp_path / "other").mkdir()
    out = server.cli("datasets", "import", str(tmp_path / "other"), "--env", ENV)
    assert out.returncode == 1 and "not a dataset folder stirl can read" in out.stderr, out.stderr
    assert [d.id for d in client.datasets.list()] == before

    # A Python that cannot be run, or that lacks the client, is named with the fix.
    monkeypatch.setenv("STIRL_PYTHON", str(tmp_path / "no-python"))
    out = server.cli("datasets", "import", str(folder), "--env", ENV)
    assert out.returncode == 1 and f"error: {folder} {NEEDS_CLIENT}" in out.stderr, out.stderr
    base = Path(sys.base_prefix) / "bin" / "python3"  # the venv's own interpreter, outside it
    if base.exists() and subprocess.run([str(base), "-c", "import stirl.formats"]).returncode:
        monkeypatch.setenv("STIRL_PYTHON", str(base))
        out = server.cli("datasets", "import", str(folder), "--env", ENV)
        assert out.returncode == 1, out.stderr
        assert out.stderr == (
            f"error: {folder} {NEEDS_CLIENT} ({base}: it cannot import stirl.formats)\n"
        )
    assert [d.id for d in client.datasets.list()] == before
