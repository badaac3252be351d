"""Config tables and `key=value` overrides → dataclasses, checked against the dataclass's annotations.

The one validation scheme of every config (runtime, trainer, evader trainer, world, bus): a
field's annotation says what it takes, and errors name the field as `where.key` (array items
as `where.key[i]`), raised as `error` (ValueError unless the caller has its own, such as the
runtime's ConfigError).

- `from_table(cls, data, where)` builds the dataclass from a parsed table (TOML, JSON): unknown
  keys are refused naming the field probably meant (`check_keys`), every value is checked
  against its annotation (numbers finite, integers not bools, arrays, nested tables, optional
  fields, `Literal` choices, `Annotated` rules: ranges such as `PositiveInt`, and `Rule`s, a value's
  own condition such as a format); a ValueError of the class's own rules joining several fields
  comes back as `error`, prefixed with `where`.
- `check(obj, where)` runs the same checks on a constructed dataclass (its `__post_init__` calls
  it, so that direct construction is checked too) and stores the converted values.
- `overrides(items, cls, where)` reads command-line `key=value` items (dotted keys into nested
  tables) as a table, each value read from its text as its field's type: `lr=3e-4`,
  `eval_evaders=heuristic,random` (an array: comma-separated or JSON), `policy.window=8`.

Per-field rules live in the annotations; a class's `__post_init__` keeps only the rules that
join several fields. Standard library only, so the base install stays light.
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import json
import math
import types
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Callable, Iterable


@dataclass(frozen=True)
class Range:
    """Bounds of a number, written into its annotation: `Annotated[float, Range(gt=0)]`."""

    ge: float | None = None
    gt: float | None = None
    le: float | None = None
    lt: float | None = None
    why: str = ""  # the reason for the bounds, given with the error

    def check(self, value, name: str, error: type[Exception]) -> None:
        inside = ((self.ge is None or value >= self.ge) and (self.gt is None or value > self.gt)
                  and (self.le is None or value <= self.le) and (self.lt is None or value < self.lt))
        if not inside:
            raise error(f"{name}: must be {self.text()}{f' ({self.why})' if self.why else ''}, got {value!r}")

    def text(self) -> str:
        if self.ge is not None and self.le is not None:
            return f"in {self.ge:g}–{self.le:g}"
        low = [f"{s} {b:g}" for b, s in ((self.ge, ">="), (self.gt, ">")) if b is not None]
        high = [f"{s} {b:g}" for b, s in ((self.le, "<="), (self.lt, "<")) if b is not None]
        return " and ".join(low + high)


PositiveInt = Annotated[int, Range(ge=1)]
NonNegativeInt = Annotated[int, Range(ge=0)]
PositiveFloat = Annotated[float, Range(gt=0)]
NonNegativeFloat = Annotated[float, Range(ge=0)]
Fraction = Annotated[float, Range(ge=0, lt=1)]  # [0, 1)
Probability = Annotated[float, Range(ge=0, le=1)]  # [0, 1]


@dataclass(frozen=True)
class Rule:
    """A condition of a value's own beyond its range (a format), written into its annotation:
    `Annotated[str, Rule(is_endpoint, "proto/host:port")]`; `text` completes "must be …"."""

    test: Callable[[object], bool]
    text: str

    def check(self, value, name: str, error: type[Exception]) -> None:
        if not self.test(value):
            raise error(f"{name}: must be {self.text}, got {value!r}")


NonEmpty = Rule(bool, "non-empty")  # a list or text with something in it: `Annotated[list[str], NonEmpty]`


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
    hints = _hints(cls)
    values = {}
    for f in dataclasses.fields(cls):
        name = _join(where, f.name)
        if f.name not in data:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise error(f"{name}: missing")
            continue
        values[f.name] = _value(hints[f.name], data[f.name], name, error)
    try:
        return cls(**values)
    except error:
        raise
    except ValueError as err:  # a rule of the class's __post_init__ joining several fields
        raise error(f"{where or 'config'}: {err}") from None


def check(obj, where: str = "", error: type[Exception] = ValueError) -> None:
    """Check every field of the dataclass instance `obj` against its annotation; store the converted values."""
    hints = _hints(type(obj))
    for f in dataclasses.fields(obj):
        if f.init:
            object.__setattr__(obj, f.name, _value(hints[f.name], getattr(obj, f.name), _join(where, f.name), error))


def overrides(items: Iterable[str], cls, where: str = "", error: type[Exception] = ValueError) -> dict:
    """`key=value` items as a nested table over the dataclass `cls`, each value read as its field's type."""
    table: dict = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or not key:
            raise error(f"override {item!r} is not key=value")
        node, kind, name = table, cls, where
        *parents, last = key.split(".")
        for part in parents:
            kind, name = _field_kind(kind, part, name, error), _join(name, part)
            if not (dataclasses.is_dataclass(_base(kind)) or _base(kind) is dict):
                raise error(f"{name}: is not a table (give {name}=VALUE)")
            node = node.setdefault(part, {})
        kind, name = _field_kind(kind, last, name, error), _join(name, last)
        node[last] = _from_text(kind, text, name, error)
    return table


def merge(base: dict, layer: dict) -> dict:
    """`base` with `layer` over it, nested tables merged key by key."""
    out = dict(base)
    for key, value in layer.items():
        out[key] = merge(out[key], value) if isinstance(value, dict) and isinstance(out.get(key), dict) else value
    return out


# ---- the checks ---------------------------------------------------------------------
@functools.cache
def _hints(cls) -> dict:
    return typing.get_type_hints(cls, include_extras=True)


def _join(where: str, key: str) -> str:
    return f"{where}.{key}" if where else key


def _base(kind):
    """The type under Annotated and Optional."""
    if typing.get_origin(kind) is Annotated:
        return _base(typing.get_args(kind)[0])
    if typing.get_origin(kind) in (typing.Union, types.UnionType):
        options = [a for a in typing.get_args(kind) if a is not type(None)]
        return _base(options[0]) if len(options) == 1 else kind
    return typing.get_origin(kind) or kind


def _field_kind(cls, key: str, where: str, error: type[Exception]):
    """The annotation of field `key` of `cls` (a dataclass); None (anything) inside a plain table."""
    cls = _base(cls)
    if not dataclasses.is_dataclass(cls):
        return None
    check_keys({key: None}, cls, where, error)
    return _hints(cls)[key]


def _value(kind, value, name: str, error: type[Exception]):
    origin, args = typing.get_origin(kind), typing.get_args(kind)
    if origin is Annotated:
        value = _value(args[0], value, name, error)
        for rule in kind.__metadata__:
            rule.check(value, name, error)
        return value
    if origin is typing.Literal:
        if value not in args:
            raise error(f"{name}: must be one of {', '.join(map(repr, args))}, got {value!r}")
        return value
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        options = [a for a in args if a is not type(None)]
        errors = []
        for option in options:
            try:
                return _value(option, value, name, error)
            except error as err:
                errors.append(str(err))
        if len(options) == 1:
            raise error(errors[0])
        raise error(f"{name}: expected {' or '.join(_type_name(a) for a in options)}, "
                    f"got {type(value).__name__} {value!r}")
    if origin in (tuple, list):
        if not isinstance(value, (list, tuple)):
            raise error(f"{name}: expected an array, got {type(value).__name__} {value!r}")
        items = [_value(args[0], v, f"{name}[{i}]", error) for i, v in enumerate(value)] if args else list(value)
        return origin(items)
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
    if kind is int and isinstance(value, bool) or not isinstance(value, origin or kind):
        raise error(f"{name}: expected {_type_name(kind)}, got {type(value).__name__} {value!r}")
    return value


def _from_text(kind, text: str, name: str, error: type[Exception]):
    """An override's text as a value of `kind` (checked later by `_value`, which names the field)."""
    base = _base(kind)
    if kind is not None and type(None) in typing.get_args(kind) and text.lower() in ("none", "null"):
        return None
    if base is bool:
        lowered = text.lower()
        if lowered not in ("true", "false"):
            raise error(f"{name}: expected true or false, got {text!r}")
        return lowered == "true"
    if base in (int, float):
        try:
            return base(text)
        except ValueError:
            raise error(f"{name}: expected {_type_name(base)}, got {text!r}") from None
    if base in (list, tuple):
        if text.startswith("["):
            return _json(text, name, error)
        item = (typing.get_args(_unannotated(kind)) or (str,))[0]
        return [_from_text(item, part, f"{name}[{i}]", error) for i, part in enumerate(text.split(","))] if text else []
    if dataclasses.is_dataclass(base):
        raise error(f"{name}: is a table; set its fields as {name}.KEY=VALUE")
    if base in (str, Path, typing.Literal):
        return text
    try:  # a plain table's value (anything): JSON where it parses, else the text
        return json.loads(text)
    except ValueError:
        return text


def _unannotated(kind):
    while typing.get_origin(kind) is Annotated or (typing.get_origin(kind) in (typing.Union, types.UnionType)):
        kind = typing.get_args(kind)[0]
    return kind


def _json(text: str, name: str, error: type[Exception]):
    try:
        return json.loads(text)
    except ValueError as err:
        raise error(f"{name}: not a JSON array ({err}): {text!r}") from None


def _type_name(kind) -> str:
    kind = _unannotated(kind)
    if typing.get_origin(kind) is typing.Literal:
        return "one of " + ", ".join(map(repr, typing.get_args(kind)))
    if typing.get_origin(kind) in (list, tuple):
        return "an array"
    return {float: "a number", int: "an integer", str: "a string", bool: "true or false",
            dict: "a table"}.get(kind, getattr(kind, "__name__", str(kind)))
