"""Config tables → frozen dataclasses, checked against the dataclass: the one validation of keys and types.

`check_keys(data, cls, where)` refuses a key that is not a field of `cls`, naming it (and the
field it was probably meant to be); `from_table(cls, data, where)` also checks every value
against the field's annotation (numbers finite, integers not bools, arrays, nested tables,
optional fields) and builds the dataclass. Errors name the field as `where.key` (array items
as `where.key[i]`) and are raised as `error` (ValueError unless the caller has its own, such
as the runtime's ConfigError). Used by runtime/config.py, sim/motion.py, sim/world.py,
comms/bus.py, models/magrpo.py and models/ddpg_evader.py; standard library only, so the base install stays light.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import types
import typing
from pathlib import Path


def check_keys(data: dict, cls, where: str = "", error: type[Exception] = ValueError,
               hidden: tuple[str, ...] = ()) -> None:
    """`error` naming every key of `data` that is not a field of the dataclass `cls` (`hidden`: fields
    accepted but not listed as known: set by code, not by a config)."""
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - names)
    if not unknown:
        return
    known = sorted(names - set(hidden))
    close = {key: match[0] for key in unknown if (match := difflib.get_close_matches(key, known, n=1, cutoff=0.6))}
    if len(unknown) == 1 and close:
        meant = f" (did you mean {close[unknown[0]]!r}?)"
    else:
        meant = f" (did you mean {', '.join(f'{v!r} for {k!r}' for k, v in close.items())}?)" if close else ""
    raise error(f"{where or 'config'}: unknown key(s) {unknown}{meant}; known: {known}")


def from_table(cls, data, where: str = "", error: type[Exception] = ValueError, hidden: tuple[str, ...] = ()):
    """The dataclass `cls` from a parsed table, every key and value checked (see the module)."""
    if not isinstance(data, dict):
        raise error(f"{where or 'config'}: expected a table, got {type(data).__name__}")
    check_keys(data, cls, where, error, hidden)
    hints = typing.get_type_hints(cls)
    values = {}
    for f in dataclasses.fields(cls):
        name = f"{where}.{f.name}" if where else f.name
        if f.name not in data:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise error(f"{name}: missing")
            continue
        values[f.name] = _value(hints[f.name], data[f.name], name, error)
    return cls(**values)


def _value(kind, value, name: str, error: type[Exception]):
    origin, args = typing.get_origin(kind), typing.get_args(kind)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        options = [a for a in args if a is not type(None)]
        for option in options:
            try:
                return _value(option, value, name, error)
            except error:
                continue
        raise error(f"{name}: expected {' or '.join(_type_name(a) for a in options)}, "
                    f"got {type(value).__name__} {value!r}")
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise error(f"{name}: expected an array, got {type(value).__name__}")
        return tuple(_value(args[0], v, f"{name}[{i}]", error) for i, v in enumerate(value))
    if dataclasses.is_dataclass(kind):
        return value if isinstance(value, kind) else from_table(kind, value, name, error)
    if kind is Path:
        return value
    if kind is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise error(f"{name}: expected a number, got {type(value).__name__} {value!r}")
        if not math.isfinite(value):
            raise error(f"{name}: must be a finite number, got {value!r}")
        return float(value)
    if kind is int and isinstance(value, bool) or not isinstance(value, kind):
        raise error(f"{name}: expected {_type_name(kind)}, got {type(value).__name__} {value!r}")
    return value


def _type_name(kind) -> str:
    return {float: "a number", int: "an integer", str: "a string", bool: "true or false",
            dict: "a table"}.get(kind, getattr(kind, "__name__", str(kind)))
