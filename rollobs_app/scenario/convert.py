"""Plain data (what a TOML file holds) ↔ frozen dataclasses, driven by their type hints.

``build(cls, data, path)`` checks every key and value against ``cls``'s fields and
raises ``ScenarioError`` with one line naming the key path; ``plain(obj)`` is the way
back (a ``None`` field is left out). ``types`` puts other classes in the place of a
field's declared one (the model's tables of a scenario; a dotted name reaches into a
table, ``observer.model``), and ``rename`` gives a field the key it has in the data.
``partial(cls)`` is ``cls`` with every key optional (an override of some of its keys).
Nothing here knows the scenario's tables.
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import math
import types as _types
import typing
from typing import Any, Literal

from ..errors import InvalidField, ScenarioError


def fields(cls_or_obj) -> list[dataclasses.Field]:
    """The fields a file can set (not a cached value with ``init=False``)."""
    return [f for f in dataclasses.fields(cls_or_obj) if f.init]


def field_names(cls: type) -> set[str]:
    return {f.name for f in fields(cls)} if dataclasses.is_dataclass(cls) else set()


def hints(cls: type, types: dict[str, type] | None = None) -> dict[str, Any]:
    names = field_names(cls)
    own = {k: v for k, v in (types or {}).items() if "." not in k}
    return {k: v for k, v in typing.get_type_hints(cls).items() if k in names} | own


def inner(types: dict[str, type] | None, name: str) -> dict[str, type] | None:
    """The part of ``types`` that reaches into field ``name``'s table."""
    head = f"{name}."
    return {k[len(head) :]: v for k, v in (types or {}).items() if k.startswith(head)} or None


def unknown(key: str, known) -> str:
    """ "unknown key", with the closest known key and the known ones."""
    close = difflib.get_close_matches(key, list(known), n=1)
    hint = f"did you mean {close[0]!r}? " if close else ""
    return f"unknown key ({hint}known here: {', '.join(known)})"


@functools.cache
def partial(cls: type) -> type:
    """``cls`` (a dataclass) with every field optional, None by default, its tables
    partial too: what a table that overrides some of ``cls``'s keys holds."""
    tps = hints(cls)
    return dataclasses.make_dataclass(
        f"Partial{cls.__name__}",
        [
            (f.name, partial(tps[f.name]) if dataclasses.is_dataclass(tps[f.name]) else tps[f.name] | None, None)
            for f in fields(cls)
        ],
        frozen=True,
        kw_only=True,
    )


def build(cls: type, data: Any, path: str, types: dict[str, type] | None = None, rename: dict | None = None):
    """``cls`` from ``data`` (a dict), each value converted to its field's type."""
    if not isinstance(data, dict):
        raise ScenarioError(f"{path.rstrip('.') or 'scenario'}: expected a table, got {show(data)}")
    rename = rename or {}
    key_of = {f: rename.get(f, f) for f in hints(cls, types)}
    field_of = {k: f for f, k in key_of.items()}
    tps = hints(cls, types)
    kwargs = {}
    for key, value in data.items():
        if key not in field_of:
            raise ScenarioError(f"{path}{key}: {unknown(key, key_of.values())}")
        kwargs[field_of[key]] = convert(tps[field_of[key]], value, f"{path}{key}", inner(types, field_of[key]))
    try:
        return cls(**kwargs)
    except InvalidField as e:
        field = e.field if "." in e.field else f"{path}{key_of.get(e.field, e.field)}"
        raise ScenarioError(f"{field}: {e.reason}") from None
    except ValueError as e:
        raise ScenarioError(f"{path.rstrip('.') or 'scenario'}: {e}") from None


def show(value: Any) -> str:
    text = repr(value)
    return text if len(text) < 60 else text[:57] + "..."


def convert(tp: Any, value: Any, path: str, types: dict[str, type] | None = None):
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp):
        return build(tp, value, path + ".", types)
    if origin in (typing.Union, _types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        return convert(args[0], value, path, types)
    if origin is Literal:
        options = typing.get_args(tp)
        if value not in options:
            raise ScenarioError(f"{path}: must be one of {', '.join(map(repr, options))}, got {show(value)}")
        return value
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, list):
            raise ScenarioError(f"{path}: expected a list, got {show(value)}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(convert(args[0], v, f"{path}[{i}]", types) for i, v in enumerate(value))
        if len(value) != len(args):
            raise ScenarioError(f"{path}: expected {len(args)} values, got {len(value)}")
        return tuple(convert(a, v, f"{path}[{i}]") for i, (a, v) in enumerate(zip(args, value)))
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ScenarioError(f"{path}: expected a number, got {show(value)}")
        if not math.isfinite(value):
            raise ScenarioError(f"{path}: must be finite, got {value}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioError(f"{path}: expected an integer, got {show(value)}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ScenarioError(f"{path}: expected a string, got {show(value)}")
        return value
    raise TypeError(f"no converter for {tp}")  # a programming error, not bad input


def plain(x, rename: dict | None = None):
    """``x`` as plain data: dataclasses as dicts (``rename``: a top-level field's key)."""
    if dataclasses.is_dataclass(x):
        rename = rename or {}
        return {
            rename.get(f.name, f.name): plain(getattr(x, f.name)) for f in fields(x) if getattr(x, f.name) is not None
        }
    if isinstance(x, (tuple, list)):
        return [plain(v) for v in x]
    return x


def merged(base: dict, over: dict) -> dict:
    """``over`` on top of ``base``, table by table (a value of ``over`` wins)."""
    out = dict(base)
    for k, v in over.items():
        out[k] = merged(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def overridden(table, over):
    """``table`` (a dataclass, or its ``partial``) with the keys ``over`` (a ``partial``
    of it, or None) sets, table by table; its checks run again (``InvalidField`` names
    the key path within ``table``)."""
    if over is None:
        return table
    changes = {}
    for f in fields(over):
        value, current = getattr(over, f.name), getattr(table, f.name)
        if dataclasses.is_dataclass(value) and current is not None:
            try:
                value = overridden(current, value)
            except InvalidField as e:
                raise InvalidField(f"{f.name}.{e.field}", e.reason) from None
        if value is not None:
            changes[f.name] = value
    return dataclasses.replace(table, **changes)
