"""stirl.formats: Minari and imitation folders, written by the real libraries from real
InvertedPendulum-v5 episodes (formats_data.py), converted to the .npz the server
imports. Shapes, values and returns; the padding of terminated episodes and the refusal
of truncated ones; the errors, with their messages; the module's entry point. No
server, and nothing is downloaded."""

from __future__ import annotations

import io
import json
import subprocess
import sys

import numpy as np
import pytest

import stirl
from formats_data import Rollout, imitation_folder, minari_folder, rollout
from stirl import formats

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning", "ignore::DeprecationWarning")

UNKNOWN = (
    "not a dataset folder stirl can read: expected a Minari dataset (data/metadata.json "
    "beside data/main_data.hdf5 or Minari's arrow episodes) or one saved by imitation's "
    "serialize.save (dataset_info.json, state.json and data-*.arrow)"
)


@pytest.fixture(autouse=True)
def minari_home(tmp_path, monkeypatch):
    """Minari writes and looks only here."""
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    return tmp_path / "minari"


@pytest.fixture(scope="module")
def upright():
    """Three zero-action episodes, each truncated by the time limit after 6 steps."""
    episodes = [rollout(seed, "zero", 6) for seed in range(3)]
    assert [(len(e), e.truncated, e.terminated) for e in episodes] == [(6, True, False)] * 3
    return episodes


@pytest.fixture(scope="module")
def mixed():
    """Two random-action episodes that fall (5 and 3 steps, terminated) and a
    zero-action one truncated after 8 steps: the longest."""
    episodes = [rollout(0, "random", 1000), rollout(3, "random", 1000), rollout(0, "zero", 8)]
    assert [(len(e), e.terminated) for e in episodes] == [(5, True), (3, True), (8, False)]
    return episodes


@pytest.fixture(scope="module")
def short_truncated():
    """Episode 1 is truncated after 2 steps, shorter than the terminated 5 and 3."""
    episodes = [rollout(0, "random", 1000), rollout(1, "zero", 2), rollout(3, "random", 1000)]
    assert [(len(e), e.terminated) for e in episodes] == [(5, True), (2, False), (3, True)]
    return episodes


def padded(episodes, horizon):
    """What the converter should make: each episode's obs, then its last one repeated."""
    obs = [np.concatenate([e.obs, np.repeat(e.obs[-1:], horizon - len(e), 0)]) for e in episodes]
    acts = [np.concatenate([e.acts, np.zeros((horizon - len(e), 1))]) for e in episodes]
    return np.stack(obs).astype(np.float32), np.stack(acts).astype(np.float32)


@pytest.mark.parametrize("data_format", ["hdf5", "arrow"])
def test_a_minari_dataset_is_read_in_each_storage_format(upright, minari_home, data_format):
    folder = minari_folder(minari_home, "upright", upright, data_format)
    assert formats.detect(folder) == "minari"
    c = formats.convert(folder)
    assert (c.format, c.episodes, c.horizon, c.padded, c.cut) == (
        f"minari/{data_format}",
        3,
        6,
        0,
        0,
    )
    want = np.stack([e.obs for e in upright]).astype(np.float32)
    assert c.obs.shape == (3, 7, 4) and c.obs.dtype == np.float32
    np.testing.assert_array_equal(c.obs, want)
    np.testing.assert_array_equal(c.acts, np.stack([e.acts for e in upright]))
    np.testing.assert_array_equal(c.returns, [e.rews.sum() for e in upright])
    assert (
        c.summary()
        == f"minari/{data_format} dataset {folder}: 3 episodes, horizon 6, obs width 4, 0 padded"
    )

    # The bytes are the .npz the server reads; the `data` folder names the same dataset.
    with np.load(io.BytesIO(c.npz_bytes())) as z:
        assert sorted(z.files) == ["acts", "obs", "returns"]
        np.testing.assert_array_equal(z["obs"], want)
        assert z["returns"].dtype == np.float64
    np.testing.assert_array_equal(formats.convert(folder / "data").obs, want)
    assert c.upload_name == formats.upload_name(folder / "data") == "upright-v0.npz"


def _as_dict(episodes, split):
    """The episodes with each observation split into a Dict: `split(obs)` -> dict."""
    return [Rollout(split(e.obs), e.acts, e.rews, e.terminated, e.truncated) for e in episodes]


def test_a_dict_observation_minari_dataset_is_flattened_in_gymnasiums_order(upright, minari_home):
    import gymnasium as gym

    box = lambda n: gym.spaces.Box(-np.inf, np.inf, (n,), np.float64)  # noqa: E731
    # Keys given out of order: the Dict sorts them, so position (0, 1) comes first.
    space = gym.spaces.Dict({"velocity": gym.spaces.Dict({"v": box(2)}), "position": box(2)})
    episodes = _as_dict(upright, lambda o: {"velocity": {"v": o[:, 2:]}, "position": o[:, :2]})
    folder = minari_folder(minari_home, "dict", episodes, observation_space=space)
    c = formats.convert(folder)
    assert (c.episodes, c.horizon, c.obs.shape) == (3, 6, (3, 7, 4))
    np.testing.assert_array_equal(c.obs, np.stack([e.obs for e in upright]).astype(np.float32))
    step = {"velocity": {"v": upright[0].obs[2, 2:]}, "position": upright[0].obs[2, :2]}
    np.testing.assert_array_equal(c.obs[0, 2], gym.spaces.flatten(space, step).astype(np.float32))


def test_a_dict_observation_with_a_discrete_part_is_refused_by_name(upright, minari_home):
    import gymnasium as gym

    space = gym.spaces.Dict(
        {"state": gym.spaces.Box(-np.inf, np.inf, (4,), np.float64), "mode": gym.spaces.Discrete(3)}
    )
    episodes = _as_dict(upright, lambda o: {"state": o, "mode": np.zeros(len(o), np.int64)})
    folder = minari_folder(minari_home, "discrete", episodes, observation_space=space)
    with pytest.raises(formats.InvalidDataset) as e:
        formats.convert(folder)
    assert str(e.value) == (
        f"{folder}: episode 0: observation 'mode' is a Discrete space; "
        "only Dicts of Boxes can be made flat"
    )


def test_terminated_short_episodes_are_padded_with_their_terminal_observation(mixed, minari_home):
    folder = minari_folder(minari_home, "mixed", mixed)
    c = formats.convert(folder)
    assert (c.episodes, c.horizon, c.padded, c.cut) == (3, 8, 2, 0)
    obs, acts = padded(mixed, 8)
    np.testing.assert_array_equal(c.obs, obs)
    np.testing.assert_array_equal(c.acts, acts)
    # Episode 1 fell after 3 steps: its 4th observation (index 3) is repeated to the end.
    assert (c.obs[1, 3:] == mixed[1].obs[3].astype(np.float32)).all() and not c.acts[1, 3:].any()
    np.testing.assert_array_equal(c.returns, [e.rews.sum() for e in mixed])
    assert (
        c.summary() == f"minari/hdf5 dataset {folder}: 3 episodes, horizon 8, obs width 4, 2 padded"
    )


def test_a_truncated_short_episode_is_refused_unless_a_horizon_cuts_it(
    short_truncated, minari_home
):
    folder = minari_folder(minari_home, "short", short_truncated)
    with pytest.raises(stirl.InvalidDataset) as e:
        formats.convert(folder)
    assert str(e.value) == (
        f"{folder}: episode 1 was truncated after 2 steps, shorter than the longest episode's 5; "
        "only terminated episodes are padded. Pass horizon=2 (--horizon 2) to cut every "
        "episode to 2 steps"
    )
    with pytest.raises(stirl.InvalidDataset) as e:
        formats.convert(folder, horizon=3)
    assert str(e.value).startswith(
        f"{folder}: episode 1 was truncated after 2 steps, shorter than horizon=3; "
    )

    c = formats.convert(folder, horizon=2)
    assert (c.episodes, c.horizon, c.padded, c.cut) == (3, 2, 0, 2)
    np.testing.assert_array_equal(
        c.obs, np.stack([e.obs[:3] for e in short_truncated]).astype(np.float32)
    )
    np.testing.assert_array_equal(c.acts, np.stack([e.acts[:2] for e in short_truncated]))
    # The returns count the kept steps only.
    np.testing.assert_array_equal(c.returns, [e.rews[:2].sum() for e in short_truncated])
    assert c.summary().endswith("obs width 4, 0 padded, 2 cut to 2 steps")

    with pytest.raises(stirl.InvalidDataset, match="horizon must be at least 1 step, got 0"):
        formats.convert(folder, horizon=0)


def test_an_imitation_folder_is_read_with_its_terminal_flags(mixed, short_truncated, tmp_path):
    folder = imitation_folder(tmp_path / "mixed", mixed)
    assert sorted(p.name for p in folder.iterdir()) == [
        "data-00000-of-00001.arrow",
        "dataset_info.json",
        "state.json",
    ]
    assert formats.detect(folder) == "imitation"
    c = formats.convert(folder)
    assert (c.format, c.episodes, c.horizon, c.padded, c.cut) == ("imitation", 3, 8, 2, 0)
    obs, acts = padded(mixed, 8)
    np.testing.assert_array_equal(c.obs, obs)
    np.testing.assert_array_equal(c.acts, acts)
    np.testing.assert_array_equal(c.returns, [e.rews.sum() for e in mixed])

    # `terminal` is True for a time-limit end too; the last info's TimeLimit.truncated
    # tells it apart, so the short truncated episode is refused...
    short = imitation_folder(tmp_path / "short", short_truncated)
    with pytest.raises(stirl.InvalidDataset, match=r"episode 1 was truncated after 2 steps"):
        formats.convert(short)
    # ...and so is one whose `terminal` is False (a fragment).
    fragment = imitation_folder(
        tmp_path / "fragment", short_truncated, time_limit_infos=False, terminal=[True, False, True]
    )
    with pytest.raises(stirl.InvalidDataset, match=r"episode 1 was truncated after 2 steps"):
        formats.convert(fragment)
    # Without either sign, every episode counts as terminated, and the short ones are padded.
    ended = imitation_folder(tmp_path / "ended", short_truncated, time_limit_infos=False)
    c = formats.convert(ended)
    assert (c.horizon, c.padded) == (5, 2)
    np.testing.assert_array_equal(c.obs, padded(short_truncated, 5)[0])


def test_time_limit_flags_are_read_as_jsonpickle_writes_them():
    import jsonpickle

    for flag, want in [
        (True, True),
        (False, False),
        (np.bool_(True), True),
        (np.bool_(False), False),
    ]:
        info = jsonpickle.encode({"TimeLimit.truncated": flag, "episode": {"r": 1.0}})
        assert formats._truncated_by_time_limit(info) is want, info
    assert not formats._truncated_by_time_limit(jsonpickle.encode({}))
    assert not formats._truncated_by_time_limit("not json")


def test_nan_observations_are_refused_with_the_episode_and_step(upright, minari_home, tmp_path):
    bad = [type(e)(e.obs.copy(), e.acts, e.rews, e.terminated, e.truncated) for e in upright]
    bad[1].obs[3, 2] = np.nan
    message = "observation 3 of episode 1 is NaN or inf (the initial observation is 0)"
    folder = minari_folder(minari_home, "nan", bad)
    with pytest.raises(stirl.InvalidDataset) as e:
        formats.convert(folder)
    assert str(e.value) == f"{folder}: {message}"
    folder = imitation_folder(tmp_path / "nan", bad)
    with pytest.raises(stirl.InvalidDataset) as e:
        formats.convert(folder)
    assert str(e.value) == f"{folder}: {message}"


def test_a_dataset_without_episodes_or_observations_is_refused(minari_home, tmp_path):
    import datasets

    empty = minari_folder(minari_home, "empty", [], obs_width=4)
    with pytest.raises(stirl.InvalidDataset) as e:
        formats.convert(empty)
    assert str(e.value) == f"{empty}: holds no episodes"

    no_rows = tmp_path / "no_rows"
    datasets.Dataset.from_dict(dict(obs=[], acts=[], infos=[], terminal=[], rews=[])).save_to_disk(
        str(no_rows)
    )
    with pytest.raises(stirl.InvalidDataset) as e:
        formats.convert(no_rows)
    assert str(e.value) == f"{no_rows}: holds no episodes"

    no_obs = tmp_path / "no_obs"
    datasets.Dataset.from_dict(dict(acts=[[[0.0]]], rews=[[1.0]])).save_to_disk(str(no_obs))
    with pytest.raises(stirl.InvalidDataset) as e:
        formats.convert(no_obs)
    assert str(e.value) == (
        f"{no_obs}: holds no `obs` column (it has acts, rews); imitation's trajectories "
        "have obs, acts, infos, terminal and rews"
    )


def test_an_unknown_layout_is_refused_with_what_was_expected(tmp_path):
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "episodes.csv").write_text("1,2\n")
    (tmp_path / "notes.txt").write_text("")
    cases = [
        (tmp_path / "other", f"{tmp_path / 'other'}: {UNKNOWN}"),
        (tmp_path / "missing", f"{tmp_path / 'missing'}: no such file or folder"),
        (
            tmp_path / "notes.txt",
            f"{tmp_path / 'notes.txt'}: expected a .npy or .npz file, or a Minari or "
            "imitation dataset folder",
        ),
    ]
    for path, message in cases:
        with pytest.raises(stirl.InvalidDataset) as e:
            formats.convert(path)
        assert str(e.value) == message
    # A Minari `metadata.json` of another kind (an arrow episode's) is not a dataset.
    (tmp_path / "episode").mkdir()
    (tmp_path / "episode" / "metadata.json").write_text('{"id": 0, "total_steps": 3}')
    with pytest.raises(stirl.InvalidDataset, match="not a dataset folder stirl can read"):
        formats.convert(tmp_path / "episode")


def test_the_client_refuses_before_sending_anything(tmp_path):
    """Nothing listens on port 1: a refusal here is the client's own, before any call."""
    (tmp_path / "other").mkdir()
    np.save(tmp_path / "states.npy", np.zeros((1, 3, 4), np.float32))
    with stirl.Client(server="127.0.0.1:1", token="0" * 32) as client:
        with pytest.raises(stirl.InvalidDataset) as e:
            client.datasets.import_(tmp_path / "other", env="InvertedPendulum-v5")
        assert str(e.value) == f"{tmp_path / 'other'}: {UNKNOWN}" and e.value.code is None
        with pytest.raises(stirl.InvalidDataset) as e:
            client.datasets.import_(tmp_path / "states.npy", env="InvertedPendulum-v5", horizon=3)
        assert str(e.value) == (
            f"{tmp_path / 'states.npy'}: horizon= applies to dataset folders; a .npy or .npz "
            "file is imported as it is"
        )


def run_module(*args: str, **kwargs) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "stirl.formats", *args], capture_output=True, text=True, **kwargs
    )


def test_the_module_writes_the_npz_and_says_what_it_read(mixed, minari_home, tmp_path):
    folder = minari_folder(minari_home, "mixed", mixed)
    out = run_module(str(folder), "--out", str(tmp_path / "mixed.npz"))
    assert out.returncode == 0, out.stderr
    assert (
        out.stdout
        == f"minari/hdf5 dataset {folder}: 3 episodes, horizon 8, obs width 4, 2 padded\n"
    )
    with np.load(tmp_path / "mixed.npz") as z:
        np.testing.assert_array_equal(z["obs"], padded(mixed, 8)[0])
        np.testing.assert_array_equal(z["returns"], [e.rews.sum() for e in mixed])

    out = run_module(str(folder), "--horizon", "3", "--out", str(tmp_path / "cut.npz"))
    assert out.returncode == 0, out.stderr
    assert out.stdout.endswith("horizon 3, obs width 4, 0 padded, 2 cut to 3 steps\n")
    assert np.load(tmp_path / "cut.npz")["obs"].shape == (3, 4, 4)

    (tmp_path / "other").mkdir()
    out = run_module(str(tmp_path / "other"), "--out", str(tmp_path / "x.npz"))
    assert (out.returncode, out.stdout) == (1, "")
    assert out.stderr == f"error: {tmp_path / 'other'}: {UNKNOWN}\n"
    assert not (tmp_path / "x.npz").exists()


def test_the_core_imports_without_the_optional_libraries(upright, minari_home, tmp_path):
    """`import stirl` and stirl.formats load none of the optional libraries; with
    minari and datasets made unimportable (None in sys.modules), reading a folder
    names the extra to install."""
    minari = minari_folder(minari_home, "upright", upright)
    imitation = imitation_folder(tmp_path / "upright", upright)
    script = f"""
import json, sys
import stirl, stirl.client, stirl.formats
loaded = sorted(m for m in ("minari", "datasets", "h5py", "pyarrow") if m in sys.modules)
sys.modules["minari"] = None
sys.modules["datasets"] = None
errors = []
for path in ({str(minari)!r}, {str(imitation)!r}):
    try:
        stirl.formats.convert(path)
    except ImportError as e:
        errors.append(str(e))
print(json.dumps({{"loaded": loaded, "errors": errors}}))
"""
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout)
    assert result["loaded"] == []
    minari_error, imitation_error = result["errors"]
    assert minari_error.startswith(
        "reading a Minari dataset needs the minari package (and h5py for its HDF5 files): "
        "pip install './client-py[minari]' ("
    ), minari_error
    assert imitation_error.startswith(
        "reading an imitation dataset needs HuggingFace's datasets package: "
        "pip install './client-py[imitation]' ("
    ), imitation_error
