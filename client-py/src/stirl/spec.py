"""A job spec as a dict or a TOML file, turned into the `stirl.v1.JobSpec` message.

The Rust CLI parses TOML straight into the proto types with serde
(`stirl_server::jobs::spec::parse_toml`; proto/build.rs adds `deny_unknown_fields`), so
a TOML key is a proto field name, a table is a nested message, and unknown keys are
refused by name. This module mirrors that by walking the message descriptors: one
table of value rules per proto field type, no list of spec keys to keep in step with
jobs.proto. The values themselves (ranges, names, combinations) are the server's to
judge; its message comes back as `InvalidSpec`."""

from __future__ import annotations

import os
import tomllib
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from google.protobuf.descriptor import FieldDescriptor
from google.protobuf.message import Message

from stirl.errors import InvalidSpec
from stirl.v1 import jobs_pb2

SpecLike = Mapping[str, Any] | str | os.PathLike


class _Refused(Exception):
    """A value of the wrong type: the problem, to be prefixed with its key."""


def _show(value: Any) -> str:
    return f"{type(value).__name__} {value!r}"


def _string(value: Any) -> str:
    if not isinstance(value, str):
        raise _Refused(f"expected a string, got {_show(value)}")
    return value


def _boolean(value: Any) -> bool:
    if not isinstance(value, bool):
        raise _Refused(f"expected true or false, got {_show(value)}")
    return value


def _number(value: Any) -> float:
    # serde reads an f64 from a TOML integer too; bool is an int in Python, not in TOML.
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise _Refused(f"expected a number, got {_show(value)}")
    return float(value)


def _unsigned(bits: int) -> Callable[[Any], int]:
    top = (1 << bits) - 1

    def check(value: Any) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise _Refused(f"expected an integer, got {_show(value)}")
        if not 0 <= value <= top:
            raise _Refused(f"expected an integer from 0 to {top}, got {value}")
        return value

    return check


# One rule per proto scalar type used in jobs.proto's spec messages. A field of any
# other type is refused by name (tests/test_spec.py checks every field is covered).
RULES: dict[int, Callable[[Any], Any]] = {
    FieldDescriptor.TYPE_STRING: _string,
    FieldDescriptor.TYPE_BOOL: _boolean,
    FieldDescriptor.TYPE_DOUBLE: _number,
    FieldDescriptor.TYPE_FLOAT: _number,
    FieldDescriptor.TYPE_UINT32: _unsigned(32),
    FieldDescriptor.TYPE_UINT64: _unsigned(64),
}


def _fill(message: Message, table: Mapping[str, Any], where: str) -> None:
    fields = message.DESCRIPTOR.fields_by_name
    for key, value in table.items():
        name = f"{where}.{key}" if where else str(key)
        field = fields.get(key)
        if field is None:
            known = ", ".join(fields)
            raise InvalidSpec(f"invalid job spec: {name}: unknown key; expected one of: {known}")
        if field.type == FieldDescriptor.TYPE_MESSAGE and not field.is_repeated:
            if not isinstance(value, Mapping):
                raise InvalidSpec(f"invalid job spec: {name}: expected a table, got {_show(value)}")
            child = getattr(message, key)
            child.SetInParent()  # an empty table is still a table, as in serde
            _fill(child, value, name)
            continue
        rule = RULES.get(field.type)
        if rule is None:
            raise InvalidSpec(f"invalid job spec: {name}: this client cannot set such a field")
        try:
            if field.is_repeated:
                if not isinstance(value, list | tuple):
                    raise _Refused(f"expected a list, got {_show(value)}")
                getattr(message, key).extend(_each(rule, value))
            else:
                setattr(message, key, rule(value))
        except _Refused as e:
            raise InvalidSpec(f"invalid job spec: {name}: {e}") from None


def _each(rule: Callable[[Any], Any], values: list | tuple) -> list:
    out = []
    for i, v in enumerate(values):
        try:
            out.append(rule(v))
        except _Refused as e:
            raise _Refused(f"item {i}: {e}") from None
    return out


def from_dict(spec: Mapping[str, Any]) -> jobs_pb2.JobSpec:
    """`{"kind": "rl", "env": ..., "sac": {"lr": 1e-3}}` as a JobSpec."""
    message = jobs_pb2.JobSpec()
    _fill(message, spec, "")
    return message


def from_toml(path: str | os.PathLike) -> jobs_pb2.JobSpec:
    """A TOML spec file (examples/) as a JobSpec. Errors start with the path, as the CLI's."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as e:
        raise InvalidSpec(f"cannot read {path}: {e.strerror or e}") from e
    try:
        table = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise InvalidSpec(f"{path}: {e}") from e
    try:
        return from_dict(table)
    except InvalidSpec as e:
        raise InvalidSpec(f"{path}: {e}") from None


def job_spec(spec: SpecLike) -> jobs_pb2.JobSpec:
    """A dict or a TOML path as a JobSpec."""
    if isinstance(spec, Mapping):
        return from_dict(spec)
    if isinstance(spec, str | os.PathLike):
        return from_toml(spec)
    raise TypeError(f"a job spec is a dict or a TOML path, not {type(spec).__name__}")
