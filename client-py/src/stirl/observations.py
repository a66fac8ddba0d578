"""Dict observations made flat, the way stirl's worker presents a Dict-observation env.

The worker wraps such an env in `gymnasium.wrappers.FlattenObservation`, so every state
the server sees, stores and scores is `gymnasium.spaces.flatten`'s vector: the Dict's
Boxes in the Dict's key order, at any depth. Datasets, policies and rewards read on the
Python side flatten the same way, so their states line up with the server's."""

from __future__ import annotations

from typing import Any

import numpy as np


def flat_rows(space: Any, obs: Any) -> np.ndarray:
    """`obs`, a batch of observations of the gymnasium Dict `space` given as
    `{key: (n, ...)}` (nested Dicts as nested dicts), as one `(n, width)` array in
    gymnasium.spaces.flatten's order. Raises ValueError naming the key when a key is
    missing, a part is not a Box, or the parts disagree on `n`."""
    parts = list(_leaves(space, obs, ""))
    rows = {len(value) for _, _, value in parts}
    if len(rows) > 1:
        counts = ", ".join(f"{name!r} {len(value)}" for name, _, value in parts)
        raise ValueError(f"the observation's parts have different numbers of rows: {counts}")
    return np.concatenate([value.reshape(len(value), -1) for _, _, value in parts], axis=1)


def is_single(space: Any, obs: Any) -> bool:
    """Whether a Dict observation `obs` is one observation of `space` rather than a
    batch: its first Box part has exactly that Box's shape."""
    _, box, value = next(iter(_leaves(space, obs, "")))
    return value.shape == box.shape


def one_row(obs: dict) -> dict:
    """One Dict observation as a batch of one: every Box part gets a leading axis."""
    return {k: one_row(v) if isinstance(v, dict) else np.asarray(v)[None] for k, v in obs.items()}


def _leaves(space: Any, obs: Any, prefix: str):
    from gymnasium import spaces

    if not isinstance(obs, dict):
        raise ValueError(
            f"observation {prefix.rstrip('.') or 'root'!r} should be a dict, "
            f"got {type(obs).__name__}"
        )
    for key, sub in space.spaces.items():
        name = f"{prefix}{key}"
        if key not in obs:
            raise ValueError(
                f"the observation has no key {name!r} (the space's keys: {list(space.spaces)})"
            )
        if isinstance(sub, spaces.Dict):
            yield from _leaves(sub, obs[key], f"{name}.")
        elif isinstance(sub, spaces.Box):
            yield name, sub, np.asarray(obs[key])
        else:
            raise ValueError(
                f"observation {name!r} is a {type(sub).__name__} space; "
                "only Dicts of Boxes can be made flat"
            )
