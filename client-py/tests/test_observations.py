"""stirl.observations: Dict observations flat in gymnasium.spaces.flatten's order, and
the errors that name the part at fault."""

from __future__ import annotations

import numpy as np
import pytest

from stirl import observations

gym = pytest.importorskip("gymnasium")


def box(*shape):
    return gym.spaces.Box(-np.inf, np.inf, shape, np.float64)


SPACE = gym.spaces.Dict({"goal": box(2), "state": gym.spaces.Dict({"q": box(3), "m": box(2, 2)})})


def test_rows_match_gymnasiums_flatten_row_by_row():
    rng = np.random.default_rng(0)
    rows = [SPACE.sample() for _ in range(4)]
    batch = {
        "goal": np.stack([r["goal"] for r in rows]),
        "state": {k: np.stack([r["state"][k] for r in rows]) for k in ("q", "m")},
    }
    expected = np.stack([gym.spaces.flatten(SPACE, r) for r in rows])
    np.testing.assert_array_equal(observations.flat_rows(SPACE, batch), expected)
    one = rows[rng.integers(4)]
    assert observations.is_single(SPACE, one) and not observations.is_single(SPACE, batch)
    np.testing.assert_array_equal(
        observations.flat_rows(SPACE, observations.one_row(one))[0], gym.spaces.flatten(SPACE, one)
    )


def test_a_missing_key_a_ragged_batch_and_a_non_box_are_named():
    good = {"goal": np.zeros((3, 2)), "state": {"q": np.zeros((3, 3)), "m": np.zeros((3, 2, 2))}}
    with pytest.raises(ValueError) as e:
        observations.flat_rows(SPACE, {**good, "state": {"q": good["state"]["q"]}})
    assert str(e.value) == "the observation has no key 'state.m' (the space's keys: ['m', 'q'])"
    with pytest.raises(ValueError) as e:
        observations.flat_rows(SPACE, {**good, "goal": np.zeros((2, 2))})
    assert str(e.value) == (
        "the observation's parts have different numbers of rows: 'goal' 2, 'state.m' 3, 'state.q' 3"
    )
    with pytest.raises(ValueError, match=r"observation 'state' should be a dict, got ndarray"):
        observations.flat_rows(SPACE, {**good, "state": np.zeros((3, 7))})
    mixed = gym.spaces.Dict({"goal": box(2), "mode": gym.spaces.Discrete(3)})
    with pytest.raises(
        ValueError, match="observation 'mode' is a Discrete space; only Dicts of Boxes"
    ):
        observations.flat_rows(mixed, {"goal": np.zeros((1, 2)), "mode": np.zeros(1)})
