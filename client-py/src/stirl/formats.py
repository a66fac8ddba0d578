"""Demonstrations in the ecosystem's formats, converted to the `.npz` that the server
imports (`stirl datasets import`, `Client.datasets.import_`):

- a Minari dataset folder (`metadata.json` and `main_data.hdf5`, or Minari's arrow
  episodes, under `data/`), read with the `minari` library (extra `[minari]`);
- a folder written by imitation's `imitation.data.serialize.save`, a HuggingFace
  `datasets` folder (`dataset_info.json`, `state.json`, `data-*.arrow`) with the
  columns obs, acts, infos, terminal, rews, read with `datasets` (extra `[imitation]`).

The result is `obs (N, T + 1, d)`, `acts (N, T, a)` and, when the episodes carry
rewards, `returns (N,)`. The horizon T is the longest episode's length. A shorter
episode that terminated is padded with its terminal observation repeated and zero
actions (the absorbing-state convention of docs/algorithms.md §3); a shorter one that
was truncated is refused, unless `horizon=T` cuts every longer episode to T steps (its
return then counts the kept steps only).

`python -m stirl.formats PATH [--horizon T] --out FILE.npz` writes that file; with
`--out` an existing folder, it writes `upload_name(PATH)` there. The `stirl` CLI runs it
that way for a folder, so the name is made here only. Neither library is needed to import
this module."""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from stirl import observations
from stirl.errors import InvalidDataset

MINARI = "minari"
IMITATION = "imitation"

_UNKNOWN = (
    "not a dataset folder stirl can read: expected a Minari dataset (data/metadata.json "
    "beside data/main_data.hdf5 or Minari's arrow episodes) or one saved by imitation's "
    "serialize.save (dataset_info.json, state.json and data-*.arrow)"
)


@dataclass
class Episode:
    """One episode as the formats store it: L + 1 observations (the initial one
    first), L actions, L rewards (None when the format has none), and whether it ended
    by termination (True) or was truncated or cut short (False)."""

    obs: np.ndarray
    acts: np.ndarray
    rews: np.ndarray | None
    terminated: bool


@dataclass
class Converted:
    """Episodes stacked to one horizon: what `npz_bytes` sends to the server."""

    format: str
    source: Path
    obs: np.ndarray  # (N, T + 1, d) float32
    acts: np.ndarray  # (N, T, a) float32
    returns: np.ndarray | None  # (N,) float64
    padded: int  # terminated episodes shorter than T
    cut: int  # episodes longer than T, cut to T steps

    @property
    def episodes(self) -> int:
        return self.obs.shape[0]

    @property
    def horizon(self) -> int:
        return self.acts.shape[1]

    @property
    def upload_name(self) -> str:
        return upload_name(self.source)

    def npz_bytes(self) -> bytes:
        arrays = {"obs": self.obs, "acts": self.acts}
        if self.returns is not None:
            arrays["returns"] = self.returns
        buf = io.BytesIO()
        # Uncompressed: the server bounds each array's declared size by the file's.
        np.savez(buf, **arrays)
        return buf.getvalue()

    def summary(self) -> str:
        line = (
            f"{self.format} dataset {self.source}: {self.episodes} episodes, "
            f"horizon {self.horizon}, obs width {self.obs.shape[2]}, {self.padded} padded"
        )
        if self.cut:
            line += f", {self.cut} cut to {self.horizon} steps"
        if self.returns is None:
            line += ", no rewards"
        return line


def upload_name(path: str | Path) -> str:
    """The file name an import of folder `path` goes under: the folder's name (its
    parent's for a Minari `data` folder), with `.npz`."""
    path = Path(path).resolve()
    name = path.parent.name if path.name == "data" and _minari_metadata(path) else path.name
    return f"{name}.npz"


def detect(path: str | Path) -> str:
    """`"minari"`, `"imitation"`, `"npy"` or `"npz"`; InvalidDataset for anything else."""
    path = Path(path)
    if not path.exists():
        raise InvalidDataset(f"{path}: no such file or folder")
    if not path.is_dir():
        if path.suffix in (".npy", ".npz"):
            return path.suffix[1:]
        raise InvalidDataset(
            f"{path}: expected a .npy or .npz file, or a Minari or imitation dataset folder"
        )
    if _minari_data_dir(path) is not None:
        return MINARI
    if (path / "dataset_info.json").is_file() and (path / "state.json").is_file():
        return IMITATION
    if (path / "dataset_dict.json").is_file():
        splits = sorted(p.name for p in path.iterdir() if p.is_dir())
        raise InvalidDataset(
            f"{path}: a HuggingFace DatasetDict (splits {', '.join(splits)}); "
            "name one split's folder"
        )
    raise InvalidDataset(f"{path}: {_UNKNOWN}")


def read_episodes(path: str | Path) -> tuple[str, list[Episode]]:
    """The format's name (`minari/hdf5`, `minari/arrow`, `imitation`) and its episodes."""
    path = Path(path)
    kind = detect(path)
    if kind == MINARI:
        return _read_minari(path)
    if kind == IMITATION:
        return IMITATION, _read_imitation(path)
    raise InvalidDataset(
        f"{path}: a .{kind} file is imported as it is; only dataset folders are converted"
    )


def convert(path: str | Path, horizon: int | None = None) -> Converted:
    """Reads a Minari or imitation folder and stacks its episodes (module docstring)."""
    path = Path(path)
    _check_horizon(horizon)
    fmt, episodes = read_episodes(path)
    return stack(episodes, horizon, path, fmt)


def _check_horizon(horizon) -> None:
    if horizon is None:
        return
    if isinstance(horizon, bool) or not isinstance(horizon, int | np.integer):
        raise InvalidDataset(f"horizon must be a whole number of steps, got {horizon!r}")
    if horizon < 1:
        raise InvalidDataset(f"horizon must be at least 1 step, got {horizon}")


def stack(
    episodes: list[Episode], horizon: int | None, source: Path, fmt: str = "episodes"
) -> Converted:
    """Checks the episodes and stacks them to one horizon, padding terminated short
    ones and refusing truncated short ones (module docstring)."""
    _check_horizon(horizon)
    if not episodes:
        raise InvalidDataset(f"{source}: holds no episodes")
    width = episodes[0].obs.shape[1]
    act_width = episodes[0].acts.shape[1]
    for i, e in enumerate(episodes):
        if e.obs.shape[1] != width:
            raise InvalidDataset(
                f"{source}: episode {i}'s observations are {e.obs.shape[1]} wide, "
                f"episode 0's {width}"
            )
        if e.acts.shape[1] != act_width:
            raise InvalidDataset(
                f"{source}: episode {i}'s actions are {e.acts.shape[1]} wide, "
                f"episode 0's {act_width}"
            )
    lengths = [len(e.acts) for e in episodes]
    t = int(horizon) if horizon is not None else max(lengths)
    short = [
        (i, n)
        for i, (n, e) in enumerate(zip(lengths, episodes, strict=True))
        if n < t and not e.terminated
    ]
    if short:
        i, n = short[0]
        k = min(n for _, n in short)
        against = f"horizon={t}" if horizon is not None else f"the longest episode's {t}"
        raise InvalidDataset(
            f"{source}: episode {i} was truncated after {n} steps, shorter than {against}; "
            f"only terminated episodes are padded. Pass horizon={k} (--horizon {k}) to cut "
            f"every episode to {k} steps"
        )
    has_rewards = all(e.rews is not None for e in episodes)
    obs = np.empty((len(episodes), t + 1, width), np.float32)
    acts = np.zeros((len(episodes), t, act_width), np.float32)
    returns = np.zeros(len(episodes), np.float64) if has_rewards else None
    padded = cut = 0
    for i, (n, e) in enumerate(zip(lengths, episodes, strict=True)):
        kept = min(n, t)
        states = e.obs[: kept + 1].astype(np.float32)
        bad = ~np.isfinite(states).all(axis=1)
        if bad.any():
            raise InvalidDataset(
                f"{source}: observation {int(np.argmax(bad))} of episode {i} is NaN or inf "
                "(the initial observation is 0)"
            )
        obs[i, : kept + 1] = states
        obs[i, kept + 1 :] = states[-1]  # a terminated short episode: its absorbing state
        acts[i, :kept] = e.acts[:kept]
        if returns is not None:
            rews = np.asarray(e.rews[:kept], np.float64)
            if not np.isfinite(rews).all():
                raise InvalidDataset(f"{source}: episode {i}'s rewards hold NaN or inf")
            returns[i] = rews.sum()
        padded += n < t
        cut += n > t
    return Converted(fmt, source, obs, acts, returns, padded, cut)


def _episode(
    source: Path, i: int, obs, acts, rews, terminated: bool, what: str = "observations"
) -> Episode:
    """One episode's arrays, checked: flat (L + 1, d) observations, (L, a) actions."""
    if isinstance(obs, dict):
        raise InvalidDataset(
            f"{source}: episode {i}'s {what} are a Dict space (keys {', '.join(obs)}); "
            "only flat Box observations can be imported"
        )
    obs = np.asarray(obs)
    if obs.dtype == object or not np.issubdtype(obs.dtype, np.number) or obs.ndim != 2:
        raise InvalidDataset(
            f"{source}: episode {i}'s {what} are {obs.dtype} of shape {obs.shape}; "
            "expected flat numeric vectors, (steps + 1, width)"
        )
    acts = None if isinstance(acts, dict) else np.asarray(acts)
    if acts is None or acts.dtype == object or not np.issubdtype(acts.dtype, np.number):
        raise InvalidDataset(f"{source}: episode {i}'s actions are not numeric arrays")
    n = len(acts)
    if n == 0:
        raise InvalidDataset(f"{source}: episode {i} has no steps")
    if len(obs) != n + 1:
        raise InvalidDataset(
            f"{source}: episode {i} has {len(obs)} observations beside {n} actions; "
            "expected one more observation than actions"
        )
    if rews is not None:
        rews = np.asarray(rews, np.float64).reshape(-1)
        if len(rews) != n:
            raise InvalidDataset(
                f"{source}: episode {i} has {len(rews)} rewards beside {n} actions"
            )
    return Episode(obs, acts.reshape(n, -1), rews, bool(terminated))


def _minari_metadata(path: Path) -> dict | None:
    """A Minari `data` folder's metadata.json (it names the `data_format`), or None."""
    meta = path / "metadata.json"
    if not meta.is_file():
        return None
    try:
        value = json.loads(meta.read_text())
    except (OSError, ValueError):
        return None
    return value if isinstance(value, dict) and "data_format" in value else None


def _minari_data_dir(path: Path) -> Path | None:
    """The dataset's `data` folder: `path/data` for a dataset folder as Minari writes it
    (`~/.minari/datasets/NAMESPACE/NAME-vN`), or `path` itself."""
    for candidate in (path / "data", path):
        if _minari_metadata(candidate) is not None:
            return candidate
    return None


def _read_minari(path: Path) -> tuple[str, list[Episode]]:
    data = _minari_data_dir(path)
    assert data is not None
    data_format = str(_minari_metadata(data)["data_format"])
    try:
        from minari import MinariDataset
    except ImportError as e:
        raise ImportError(
            "reading a Minari dataset needs the minari package (and h5py for its HDF5 "
            f"files): pip install './client-py[minari]' ({e})"
        ) from e
    try:
        dataset = MinariDataset(data)
        raw = list(dataset.iterate_episodes())
    except ImportError as e:  # minari's storages import h5py or pyarrow when used
        raise ImportError(
            f"reading a Minari dataset in its {data_format} format needs a library that is "
            f"missing: pip install './client-py[minari]' ({e})"
        ) from e
    except (ValueError, KeyError, OSError, AssertionError) as e:
        raise InvalidDataset(f"{path}: minari cannot read it: {e}") from e
    space = dataset.observation_space
    episodes = [
        _episode(
            path,
            i,
            _flat_observations(path, i, space, ep.observations),
            ep.actions,
            ep.rewards,
            len(ep.terminations) > 0 and bool(ep.terminations[-1]),
        )
        for i, ep in enumerate(raw)
    ]
    return f"{MINARI}/{data_format}", episodes


def _flat_observations(source: Path, i: int, space, obs):
    """A Dict space's observations, `{key: (L + 1, ...)}` at any depth of Boxes, as one
    (L + 1, width) array in the worker's order (stirl.observations). Other observations
    pass through unchanged."""
    from gymnasium import spaces

    if not isinstance(space, spaces.Dict) or not isinstance(obs, dict):
        return obs
    try:
        return observations.flat_rows(space, obs)
    except ValueError as e:
        raise InvalidDataset(f"{source}: episode {i}: {e}") from None


def _truncated_by_time_limit(info: str) -> bool:
    """Whether an imitation info (a jsonpickle string; a plain dict is plain JSON) says
    `TimeLimit.truncated`, as Stable-Baselines3's VecEnvs set it on a time-limit end."""
    try:
        value = json.loads(info)
    except (TypeError, ValueError):
        return False
    if not isinstance(value, dict):
        return False
    flag = value.get("TimeLimit.truncated")
    if isinstance(flag, bool):
        return flag
    # A numpy bool, as jsonpickle writes one: numpy's scalar of dtype b1 from one byte.
    text = json.dumps(flag)
    return '"b1"' in text and '"py/b64": "AQ=="' in text


def _read_imitation(path: Path) -> list[Episode]:
    try:
        import datasets
    except ImportError as e:
        raise ImportError(
            "reading an imitation dataset needs HuggingFace's datasets package: "
            f"pip install './client-py[imitation]' ({e})"
        ) from e
    try:
        state = json.loads((path / "state.json").read_text())
    except (OSError, ValueError) as e:
        raise InvalidDataset(f"{path}: cannot read state.json: {e}") from e
    if isinstance(state, dict) and state.get("_data_files") == []:
        # save_to_disk writes no shard for zero rows, and load_from_disk then fails.
        raise InvalidDataset(f"{path}: holds no episodes")
    try:
        loaded = datasets.load_from_disk(str(path))
    except (ValueError, OSError, KeyError, IndexError) as e:
        raise InvalidDataset(f"{path}: datasets cannot read it: {e}") from e
    if not isinstance(loaded, datasets.Dataset):
        raise InvalidDataset(f"{path}: a {type(loaded).__name__}; name one split's folder")
    columns = set(loaded.column_names)
    for column in ("obs", "acts"):
        if column not in columns:
            raise InvalidDataset(
                f"{path}: holds no `{column}` column (it has "
                f"{', '.join(sorted(columns)) or 'none'}); imitation's trajectories have "
                "obs, acts, infos, terminal and rews"
            )
    rows = loaded.with_format("numpy")
    episodes = []
    for i in range(len(rows)):
        row = rows[i]
        # imitation's `terminal` is True for every whole episode, a time-limit end too;
        # SB3's VecEnvs mark the latter `TimeLimit.truncated` in the last info.
        terminal = bool(row["terminal"]) if "terminal" in columns else True
        infos = row["infos"] if "infos" in columns else []
        if terminal and len(infos) and _truncated_by_time_limit(infos[-1]):
            terminal = False
        episodes.append(
            _episode(path, i, _dense(row["obs"]), _dense(row["acts"]), row.get("rews"), terminal)
        )
    return episodes


def _dense(value) -> np.ndarray:
    """A row's nested list as one array (the numpy formatter may give arrays of arrays)."""
    value = np.asarray(value)
    if value.dtype == object and len(value):
        with contextlib.suppress(ValueError):  # ragged: left for _episode to refuse
            value = np.stack([np.asarray(v) for v in value])
    return value


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m stirl.formats",
        description="Convert a Minari or imitation dataset folder to the .npz that "
        "`stirl datasets import` sends to the server.",
    )
    parser.add_argument("path", type=Path, help="the dataset folder")
    parser.add_argument("--horizon", type=int, default=None, help="cut longer episodes to T steps")
    parser.add_argument(
        "--out",
        type=Path,
        required=True,
        help="the .npz file to write, or an existing folder to write <folder name>.npz into",
    )
    args = parser.parse_args(argv)
    try:
        converted = convert(args.path, args.horizon)
        out = args.out / converted.upload_name if args.out.is_dir() else args.out
        out.write_bytes(converted.npz_bytes())
    except (InvalidDataset, ImportError, OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    print(converted.summary())
    return 0


if __name__ == "__main__":
    sys.exit(main())
