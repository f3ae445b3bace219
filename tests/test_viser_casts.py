"""``guard.cast_props_by_kind``: viser's cast of an assigned property, decided once per
type hint, gives what viser's own gives, for every hint of viser's props."""

from __future__ import annotations

import dataclasses
import typing

import numpy as np
import pytest
from viser import _assignable_props_api as api
from viser import _messages

from rollobs_app.dashboard.guard import cast_props_by_kind

VALUES = (
    np.arange(6.0).reshape(2, 3),
    np.arange(4, dtype=np.int32),
    [1, 2, 3],
    (255, 0, 0),
    (0.2, 0.5, 1.0),
    (np.ones(3), np.arange(2.0)),
    ((1.0, 2.0), (3.0, 4.0)),
    "text",
    1.5,
    7,
    True,
    None,
)


def hints() -> list[tuple[str, object]]:
    out = []
    for name in dir(_messages):
        cls = getattr(_messages, name)
        if isinstance(cls, type) and dataclasses.is_dataclass(cls) and name.endswith("Props"):
            out += [(prop, hint) for prop, hint in typing.get_type_hints(cls).items()]
    return out


def same(a, b) -> bool:
    if type(a) is not type(b):
        return False
    if isinstance(a, np.ndarray):
        nan = a.dtype.kind in "fc"
        return a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b, equal_nan=nan)
    if isinstance(a, tuple):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b, strict=True))
    return a is b or a == b


def outcome(cast, hint, value, prop):
    """What ``cast`` makes of ``value`` on a handle whose cast is ``cast`` (viser's recurses
    through its handle's method)."""
    handle = type("Handle", (), {"_cast_value_recursive": cast})()
    try:
        return handle._cast_value_recursive(hint, value, prop)
    except Exception as e:  # viser's may refuse a value: ours must refuse it alike
        return type(e)


@pytest.mark.unit
def test_casts_by_kind_are_viser_s_casts_on_every_props_hint():
    assert cast_props_by_kind() and cast_props_by_kind()  # installed, and again: idempotent
    ours = api.AssignablePropsBase._cast_value_recursive
    theirs = ours.original
    found = hints()
    assert len(found) > 100  # viser's props were found
    kinds = set()
    for prop, hint in found:
        kinds.add(str(hint))
        for value in VALUES:
            for name in (prop, "color", "colors"):  # (a uint8 array named like a colour is cast as one)
                a, b = outcome(theirs, hint, value, name), outcome(ours, hint, value, name)
                assert same(a, b) or (isinstance(a, type) and a is b), (prop, hint, value, name, a, b)
    assert any("float32" in k for k in kinds) and any("tuple" in k for k in kinds)
