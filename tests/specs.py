"""Job-spec edits for the tests. `edit_spec` parses a TOML spec (usually one of
examples/), sets dotted keys and writes TOML back, so an edit whose key the spec does
not have fails, naming the key, instead of doing nothing as a `str.replace` would.

    edit_spec(EXAMPLES / "sac" / "inverted_pendulum.toml", {"total_env_steps": 3000})
    edit_spec(text, {"irl.iterations": 2}, add={"sac.learning_starts": 200})

The text written back has the spec's keys and values in their order (keys added go
last in their table), but not its comments or layout."""

from __future__ import annotations

import math
import re
import tomllib
from collections.abc import Iterable, Mapping
from os import PathLike
from pathlib import Path
from typing import Any


class SpecKeyError(KeyError):
    """A key to set or remove that the spec lacks, or one to add that it already has."""

    def __str__(self) -> str:
        return str(self.args[0])


def edit_spec(
    spec: str | PathLike[str],
    changes: Mapping[str, Any] | None = None,
    *,
    add: Mapping[str, Any] | None = None,
    remove: Iterable[str] = (),
) -> str:
    """The TOML spec `spec` (a path, or the TOML text itself when a `str`) with edits.

    `changes`: dotted keys ("sac.batch_size") to set; each must be in the spec.
    `add`: dotted keys the caller adds on purpose; each must not be in the spec (a
    missing table on the way is created). `remove`: dotted keys to delete; each must be
    in the spec. A key the spec does not allow for raises SpecKeyError naming it."""
    text = Path(spec).read_text() if isinstance(spec, PathLike) else spec
    data = tomllib.loads(text)
    changes, add, remove = dict(changes or {}), dict(add or {}), list(remove)
    twice = (changes.keys() & add.keys()) | (changes.keys() & set(remove)) | (add.keys() & set(remove))
    if twice:
        raise ValueError(f"keys edited more than one way: {sorted(twice)}")
    for key, value in changes.items():
        table, leaf = _parent(data, key, create=False)
        if leaf not in table:
            raise SpecKeyError(f"the spec has no key `{key}` to set (pass it in add= to add it)")
        table[leaf] = value
    for key, value in add.items():
        table, leaf = _parent(data, key, create=True)
        if leaf in table:
            raise SpecKeyError(f"the spec already has `{key}` (= {table[leaf]!r}); set it instead")
        table[leaf] = value
    for key in remove:
        table, leaf = _parent(data, key, create=False)
        if leaf not in table:
            raise SpecKeyError(f"the spec has no key `{key}` to remove")
        del table[leaf]
    return dumps(data)


def _parent(data: dict, key: str, create: bool) -> tuple[dict, str]:
    """The table that holds dotted `key`, and the key's last part."""
    parts = key.split(".")
    if not all(parts):
        raise ValueError(f"`{key}` is not a dotted key")
    table = data
    for i, part in enumerate(parts[:-1]):
        prefix = ".".join(parts[: i + 1])
        if part not in table:
            if not create:
                raise SpecKeyError(f"the spec has no table `{prefix}` (for `{key}`)")
            table[part] = {}
        table = table[part]
        if not isinstance(table, dict):
            raise SpecKeyError(f"`{prefix}` is not a table in the spec (for `{key}`)")
    return table, parts[-1]


def dumps(data: Mapping[str, Any]) -> str:
    """TOML for `data`: a table of str, int, float, bool, lists of those, and tables.
    Other values (a datetime, None, a list of tables) raise TypeError naming the key."""
    lines: list[str] = []
    _table(lines, data, ())
    return "\n".join(lines) + "\n" if lines else ""


def _table(lines: list[str], table: Mapping[str, Any], path: tuple[str, ...]) -> None:
    values = [(k, v) for k, v in table.items() if not isinstance(v, Mapping)]
    tables = [(k, v) for k, v in table.items() if isinstance(v, Mapping)]
    if path and (values or not tables):  # a table with only subtables needs no header
        if lines:
            lines.append("")
        lines.append(f"[{'.'.join(_key(p) for p in path)}]")
    for k, v in values:
        lines.append(f"{_key(k)} = {_value(v, (*path, k))}")
    for k, v in tables:
        _table(lines, v, (*path, k))


_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")
_ESCAPES = {'"': '\\"', "\\": "\\\\", "\b": "\\b", "\t": "\\t", "\n": "\\n"}
_ESCAPES |= {"\f": "\\f", "\r": "\\r"}


def _key(key: str) -> str:
    return key if _BARE_KEY.fullmatch(key) else _string(key)


def _string(text: str) -> str:
    def char(c: str) -> str:
        if c in _ESCAPES:
            return _ESCAPES[c]
        return f"\\u{ord(c):04X}" if ord(c) < 0x20 or ord(c) == 0x7F else c

    return '"' + "".join(char(c) for c in text) + '"'


def _value(value: Any, path: tuple[str, ...]) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)  # always has a "." or an exponent: TOML reads it as a float
    if isinstance(value, str):
        return _string(value)
    if isinstance(value, list | tuple):
        items = ", ".join(_value(v, (*path, str(i))) for i, v in enumerate(value))
        return f"[{items}]"
    where = ".".join(path)
    raise TypeError(f"`{where}`: cannot write a {type(value).__name__} as TOML here")
