"""The configuration as TOML: read (every key checked, an unknown key named) and written."""

from __future__ import annotations

import dataclasses
import os
import tomllib
import types
import typing
import warnings
from pathlib import Path
from typing import Any, Literal

from somik.config.files import decode_text, read_user_file, write_output
from somik.config.sections import BOOL_CHOICES, Phase, SomikConfig
from somik.errors import ConfigError, SomikError

MAX_CONFIG_BYTES = 1_000_000
"""Largest TOML file read (configs are a few kilobytes; this bounds uploads)."""

MAX_TOML_DEPTH = 64
"""Deepest nesting of arrays and inline tables read from a TOML file (a somik config uses 2)."""


def _type_name(tp: Any) -> str:
    origin = typing.get_origin(tp)
    if origin is Literal:
        return " or ".join(repr(a) for a in typing.get_args(tp))
    if origin is tuple:
        return "an array"
    return getattr(tp, "__name__", str(tp))


def _coerce(where: str, tp: Any, value: Any) -> Any:
    """Turn a TOML value into the field type ``tp`` (shape only; values are checked later)."""
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ConfigError(f"{where} must be a table, got {value!r}")
        return _from_dict(tp, value, where)
    if origin is Literal:
        if isinstance(value, bool) and tp in BOOL_CHOICES:
            value = BOOL_CHOICES[tp][value]  # an old file's true/false
        if value not in typing.get_args(tp):
            raise ConfigError(f"{where} must be {_type_name(tp)}, got {value!r}")
        return value
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, list | tuple):
            if len(args) == 2 and args[1] is Ellipsis and isinstance(value, int | float):
                value = [value]  # a single number for every joint
            else:
                raise ConfigError(f"{where} must be an array, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(f"{where}[{i}]", args[0], v) for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(f"{where} must have {len(args)} values, got {len(value)}")
        pairs = enumerate(zip(args, value, strict=True))
        return tuple(_coerce(f"{where}[{i}]", a, v) for i, (a, v) in pairs)
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where} must be true or false, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{where} must be a number, got {value!r}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where} must be an integer, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where} must be a string, got {value!r}")
        return value
    if isinstance(tp, types.UnionType):
        kinds = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(kinds) == 1:  # X | None: TOML has no null, a missing key is the None
            return _coerce(where, kinds[0], value)
        raise ConfigError(f"{where}: unsupported field type {tp}")  # not used by any section
    return value


TOML_KEYS: dict[type, dict[str, str]] = {Phase: {"radius": "N"}}
"""Fields written under another key in TOML: a schedule row's N(t) is ``N`` (Table 1's name:
``learning.neighbourhood_n`` says whether it is the region's width, radius or area; the field's
old key ``radius`` said one of them). The old key is still read, with a one-line note."""


def toml_key(cls: type, name: str) -> str:
    """The TOML key of field ``name`` of ``cls``."""
    return TOML_KEYS.get(cls, {}).get(name, name)


def renamed_keys(cls: type, data: dict[str, Any], where: str) -> dict[str, Any]:
    """``data`` with its TOML keys read as field names (an old key accepted, with a note)."""
    keys = TOML_KEYS.get(cls)
    if not keys:
        return data
    data = dict(data)
    for name, key in keys.items():
        if key in data:
            data[name] = data.pop(key)
        elif name in data:
            warnings.warn(f"[{where}] key {name} is now {key} (the same value); "
                          f"write {key} = {data[name]!r}", FutureWarning, stacklevel=4)
    return data


def _from_dict(cls: type, data: dict[str, Any], where: str) -> Any:
    hints = typing.get_type_hints(cls)
    data = renamed_keys(cls, data, where)
    names = [f.name for f in dataclasses.fields(cls)]
    unknown = sorted(set(data) - set(names))
    if unknown:
        raise ConfigError(
            f"unknown key{'s' if len(unknown) > 1 else ''} {', '.join(unknown)} in "
            f"[{where or 'top level'}]; valid keys: "
            f"{', '.join(toml_key(cls, n) for n in names)}"
        )
    kwargs = {
        k: _coerce(f"{where}.{k}" if where else k, hints[k], v) for k, v in data.items()
    }
    required = [f.name for f in dataclasses.fields(cls)
                if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING]
    missing = [toml_key(cls, name) for name in required if name not in data]
    if missing:  # Phase rows have no defaults
        raise ConfigError(
            f"missing key{'s' if len(missing) > 1 else ''} {', '.join(missing)} in [{where}]; "
            f"each needs {', '.join(toml_key(cls, n) for n in required)}"
        )
    return cls(**kwargs)


def config_from_dict(data: dict[str, Any]) -> SomikConfig:
    """Build a :class:`SomikConfig` from nested dicts (missing keys take their defaults)."""
    return _from_dict(SomikConfig, data, "")


def toml_depth(text: str) -> int:
    """How deep ``text`` nests arrays and inline tables (brackets outside strings and comments),
    found by one pass without recursion. Python's TOML reader recurses once per level, so a text
    nested some 500 deep exhausts its stack: :func:`parse_toml` asks this first."""
    depth = deepest = 0
    i, n = 0, len(text)
    while i < n:
        c = text[i]
        if c == "#":
            newline = text.find("\n", i)
            i = n if newline < 0 else newline
            continue
        if c in "\"'":
            quote = c * 3 if text.startswith(c * 3, i) else c
            i += len(quote)
            while i < n and not text.startswith(quote, i):
                if len(quote) == 1 and text[i] == "\n":
                    break  # an unterminated string: the reader names it
                i += 2 if c == '"' and text[i] == "\\" else 1
            i += len(quote)
            continue
        if c in "[{":
            depth += 1
            deepest = max(deepest, depth)
        elif c in "]}":
            depth = max(depth - 1, 0)
        i += 1
    return deepest


def parse_toml(text: str, what: str, error: type[SomikError] = ConfigError) -> dict[str, Any]:
    """Parse TOML ``text`` (the contents of ``what``, for the messages) into nested dicts; a text
    nested deeper than :data:`MAX_TOML_DEPTH` or not valid TOML is a one-line ``error``."""
    depth = toml_depth(text)
    if depth > MAX_TOML_DEPTH:
        raise error(
            f"{what} nests arrays or tables {depth} levels deep; at most {MAX_TOML_DEPTH} are read"
        )
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise error(f"{what} is not valid TOML: {reason}") from None
    except RecursionError:  # only if the depth check above was fooled
        raise error(f"{what} nests arrays or tables too deep to be read") from None


def loads_config(text: str) -> SomikConfig:
    """Parse TOML text into a :class:`SomikConfig`; raise :class:`ConfigError` if invalid."""
    return config_from_dict(parse_toml(text, "the config"))


def load_config(path: str | os.PathLike[str]) -> SomikConfig:
    """Read a TOML config file (at most :data:`MAX_CONFIG_BYTES`)."""
    raw = read_user_file(path, what="config", kind="a TOML file", limit=MAX_CONFIG_BYTES)
    what = f"config {Path(path)}"
    return config_from_dict(parse_toml(decode_text(raw, what), what))


def _toml_string(value: str, where: str) -> str:
    """``value`` as a TOML basic string: quote, backslash and every control character escaped
    (TOML allows none of them raw), so that :func:`loads_config` reads back the same text."""
    try:
        value.encode("utf-8")
    except UnicodeEncodeError:
        raise ConfigError(
            f"{where} {value!r} holds bytes that are not UTF-8 (a file name in another "
            "encoding?) and cannot be written to a TOML config; rename the file"
        ) from None
    out = []
    for ch in value:
        if ch in '"\\':
            out.append("\\" + ch)
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04x}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def _toml_value(value: Any, where: str) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, str):
        return _toml_string(value, where)
    if isinstance(value, tuple | list):
        return "[" + ", ".join(_toml_value(v, where) for v in value) + "]"
    raise TypeError(f"cannot write {value!r} to TOML")


def dumps_config(config: SomikConfig) -> str:
    """The configuration as TOML text (every key written; :func:`loads_config` reads it back).

    Raises:
        ConfigError: a text value (the URDF's file name) is not UTF-8 and has no TOML form.
    """
    lines: list[str] = ["# somik configuration", ""]
    for section in dataclasses.fields(config):
        value = getattr(config, section.name)
        tables: list[tuple[str, Any]] = []
        lines.append(f"[{section.name}]")
        for f in dataclasses.fields(value):
            item = getattr(value, f.name)
            if isinstance(item, tuple) and item and dataclasses.is_dataclass(item[0]):
                tables.append((f.name, item))
                continue
            if item is None:  # TOML has no null: a missing key reads back as None
                continue
            lines.append(f"{f.name} = {_toml_value(item, f'{section.name}.{f.name}')}")
        lines.append("")
        for name, rows in tables:
            for row in rows:
                lines.append(f"[[{section.name}.{name}]]")
                for f in dataclasses.fields(row):
                    where = f"{section.name}.{name}.{f.name}"
                    key = toml_key(type(row), f.name)
                    lines.append(f"{key} = {_toml_value(getattr(row, f.name), where)}")
                lines.append("")
    return "\n".join(lines)


def save_config(config: SomikConfig, path: str | os.PathLike[str]) -> Path:
    """Write the configuration as TOML (see :func:`write_output`)."""
    return write_output(path, dumps_config(config), what="config")
