"""tests/specs.py on its own (no server): edits of example specs, the refusals that
name the key, and TOML written back that parses to the same values."""

from __future__ import annotations

import copy
import math
import tomllib
from datetime import date
from pathlib import Path

import pytest

from specs import SpecKeyError, dumps, edit_spec

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
PENDULUM = EXAMPLES / "sac" / "inverted_pendulum.toml"


def example(path: Path) -> dict:
    return tomllib.loads(path.read_text())


def test_setting_top_level_and_nested_keys_changes_only_those():
    edited = tomllib.loads(edit_spec(PENDULUM, {"sac.batch_size": 64, "seed": 2, "eval.episodes": 3}))
    want = copy.deepcopy(example(PENDULUM))
    want["sac"]["batch_size"], want["seed"], want["eval"]["episodes"] = 64, 2, 3
    assert edited == want


def test_a_spec_given_as_text_is_edited_the_same_as_its_file():
    text = PENDULUM.read_text()
    assert edit_spec(text, {"total_env_steps": 3000}) == edit_spec(PENDULUM, {"total_env_steps": 3000})


@pytest.mark.parametrize("key", ["sac.batchsize", "total_steps", "eval.every", "critic.clip"])
def test_setting_a_key_the_spec_lacks_raises_naming_it(key):
    with pytest.raises(SpecKeyError, match=f"`{key}`") as raised:
        edit_spec(PENDULUM, {key: 1})
    assert isinstance(raised.value, KeyError)


def test_a_key_under_a_value_that_is_not_a_table_is_refused():
    with pytest.raises(SpecKeyError, match="`seed` is not a table"):
        edit_spec(PENDULUM, {"seed.value": 1})


def test_add_puts_new_keys_in_existing_and_new_tables():
    edited = tomllib.loads(
        edit_spec(
            PENDULUM,
            {"sac.lr": 0.002},
            add={"sac.learning_rate": 0.1, "reward.checkpoint": "j-1", "horizon": 50},
        )
    )
    want = copy.deepcopy(example(PENDULUM))
    want["sac"] |= {"lr": 0.002, "learning_rate": 0.1}
    want |= {"reward": {"checkpoint": "j-1"}, "horizon": 50}
    assert edited == want


def test_adding_a_key_the_spec_already_has_raises_naming_it():
    with pytest.raises(SpecKeyError, match="`sac.learning_starts`"):
        edit_spec(PENDULUM, add={"sac.learning_starts": 200})


def test_remove_deletes_keys_and_refuses_missing_ones():
    edited = tomllib.loads(edit_spec(PENDULUM, remove=["sac.lr", "learner"]))
    want = copy.deepcopy(example(PENDULUM))
    del want["sac"]["lr"], want["learner"]
    assert edited == want
    with pytest.raises(SpecKeyError, match="`irl.constraint`"):
        edit_spec(PENDULUM, remove=["irl.constraint"])


def test_a_key_edited_two_ways_is_refused():
    with pytest.raises(ValueError, match="sac.lr"):
        edit_spec(PENDULUM, {"sac.lr": 0.1}, remove=["sac.lr"])


def test_placeholders_are_string_values_set_like_any_other_key():
    spec = EXAMPLES / "collect" / "point_maze.toml"
    assert example(spec)["collect"]["job"] == "EXPERT_JOB_ID"
    edited = tomllib.loads(edit_spec(spec, {"collect.job": "j-0123"}))
    assert edited["collect"]["job"] == "j-0123"


@pytest.mark.parametrize("path", sorted(EXAMPLES.rglob("*.toml")), ids=lambda p: str(p.relative_to(EXAMPLES)))
def test_every_example_round_trips_to_the_same_values(path):
    assert tomllib.loads(edit_spec(path)) == example(path)


def test_the_text_written_has_top_level_keys_first_then_each_table():
    data = {"kind": "rl", "sac": {"hidden": [64, 64]}, "seed": 1, "eval": {}}
    assert dumps(data) == 'kind = "rl"\nseed = 1\n\n[sac]\nhidden = [64, 64]\n\n[eval]\n'


def test_awkward_values_and_keys_round_trip():
    data = {
        "text": 'quote " backslash \\ newline \n tab \t bell \x07 del \x7f é 路',
        "floats": [0.0, -0.001, 1e-07, 1e16, 3.0, math.inf, -math.inf],
        "ints": [0, -3, 2**40],
        "flags": [True, False],
        "nested": [[1, 2], ["a"], []],
        "stirl/PointMaze-v0": {"a key": 1, "bare_key-2": 2},
        "a": {"b": {"c": {"d": 1.5}}, "e": 2},
    }
    assert tomllib.loads(dumps(data)) == data
    assert math.isnan(tomllib.loads(dumps({"x": math.nan}))["x"])
    assert tomllib.loads(dumps({"zero": 0.0}))["zero"] == 0.0
    assert isinstance(tomllib.loads(dumps({"zero": 0.0}))["zero"], float)


@pytest.mark.parametrize("value", [None, date(2024, 1, 1), [{"a": 1}], {1, 2}])
def test_values_toml_cannot_hold_here_raise_naming_the_key(value):
    with pytest.raises(TypeError, match="`sac.odd"):
        edit_spec(PENDULUM, add={"sac.odd": value})
