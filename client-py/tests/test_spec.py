"""The dict/TOML → JobSpec conversion: every example spec maps key for key onto the
proto, unknown keys and wrong types are refused by their dotted key, and every field
of the spec messages has a rule (so a new proto field type cannot slip through)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from google.protobuf.descriptor import FieldDescriptor
from google.protobuf.json_format import MessageToDict

from stirl import InvalidSpec
from stirl.spec import RULES, from_dict, from_toml, job_spec
from stirl.v1 import jobs_pb2

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def _same(a, b) -> bool:
    """Equal trees, numbers compared as floats (TOML 3 and proto 3.0 are one value)."""
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, bool) or isinstance(b, bool) or isinstance(a, str) or isinstance(b, str):
        return a == b
    return math.isclose(float(a), float(b), rel_tol=1e-6)


@pytest.mark.parametrize("path", sorted(EXAMPLES.rglob("*.toml")), ids=lambda p: p.name)
def test_every_example_maps_key_for_key_onto_the_proto(path):
    import tomllib

    table = tomllib.loads(path.read_text())
    spec = from_toml(path)
    # int64-valued fields come back from MessageToDict as strings; numbers are numbers.
    back = MessageToDict(spec, preserving_proto_field_name=True)
    assert _same(_numbers(back), table), (back, table)


def _numbers(tree):
    if isinstance(tree, dict):
        return {k: _numbers(v) for k, v in tree.items()}
    if isinstance(tree, list):
        return [_numbers(v) for v in tree]
    if isinstance(tree, str) and tree.isdigit():
        return int(tree)
    return tree


def test_a_dict_sets_nested_tables_lists_and_numbers():
    spec = job_spec(
        {
            "kind": "rl",
            "env": "InvertedPendulum-v5",
            "seed": 3,
            "sac": {"hidden": [64, 64], "lr": 1, "auto_alpha": False},
            "eval": {},
        }
    )
    assert (spec.kind, spec.env, spec.seed) == ("rl", "InvertedPendulum-v5", 3)
    assert list(spec.sac.hidden) == [64, 64] and spec.sac.lr == 1.0 and spec.sac.auto_alpha is False
    # An empty table is present, as serde's Some(default) is; an absent one is not.
    assert spec.HasField("eval") and not spec.HasField("irl")
    # An unset optional stays unset, so the server's default applies.
    assert not spec.HasField("total_env_steps") and not spec.sac.HasField("gamma")


@pytest.mark.parametrize(
    "spec, message",
    [
        (
            {"kind": "rl", "sac": {"lrr": 1}},
            "invalid job spec: sac.lrr: unknown key; expected one of: hidden, lr,",
        ),
        ({"knd": "rl"}, "invalid job spec: knd: unknown key; expected one of: kind, name, env,"),
        (
            {"seed": -1},
            "invalid job spec: seed: expected an integer from 0 to 18446744073709551615, got -1",
        ),
        ({"seed": 1.5}, "invalid job spec: seed: expected an integer, got float 1.5"),
        ({"seed": True}, "invalid job spec: seed: expected an integer, got bool True"),
        (
            {"eval": {"episodes": 1 << 32}},
            "invalid job spec: eval.episodes: expected an integer from 0 to 4294967295",
        ),
        ({"sac": {"lr": "fast"}}, "invalid job spec: sac.lr: expected a number, got str 'fast'"),
        (
            {"sac": {"hidden": [64, "a"]}},
            "invalid job spec: sac.hidden: item 1: expected an integer, got str 'a'",
        ),
        ({"sac": {"hidden": 64}}, "invalid job spec: sac.hidden: expected a list, got int 64"),
        ({"sac": 5}, "invalid job spec: sac: expected a table, got int 5"),
        ({"kind": 1}, "invalid job spec: kind: expected a string, got int 1"),
        (
            {"collect": {"random": "yes"}},
            "invalid job spec: collect.random: expected true or false, got str 'yes'",
        ),
    ],
)
def test_wrong_keys_and_types_are_refused_by_their_dotted_key(spec, message):
    with pytest.raises(InvalidSpec) as e:
        from_dict(spec)
    assert str(e.value).startswith(message), str(e.value)
    assert e.value.code is None  # refused here: nothing was sent


def test_a_toml_file_s_errors_start_with_its_path(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('kind = "rl"\n[sac]\nlrr = 0.1\n')
    with pytest.raises(InvalidSpec, match=rf"^{bad}: invalid job spec: sac.lrr: unknown key"):
        from_toml(bad)
    bad.write_text("kind = \n")
    with pytest.raises(InvalidSpec, match=rf"^{bad}: Invalid value"):
        from_toml(bad)
    with pytest.raises(InvalidSpec, match=r"^cannot read .*missing.toml: No such file"):
        job_spec(tmp_path / "missing.toml")
    with pytest.raises(TypeError, match="a job spec is a dict or a TOML path"):
        job_spec(42)


def _fields(message, seen):
    for field in message.fields:
        if field.type == FieldDescriptor.TYPE_MESSAGE:
            if field.message_type.full_name not in seen:
                seen.add(field.message_type.full_name)
                yield from _fields(field.message_type, seen)
        else:
            yield field


def test_every_spec_field_has_a_rule():
    fields = list(_fields(jobs_pb2.JobSpec.DESCRIPTOR, set()))
    assert len(fields) > 60, len(fields)
    missing = [f.full_name for f in fields if f.type not in RULES]
    assert not missing, f"no conversion rule for {missing}: add one to stirl.spec.RULES"
