"""Field checks for the frozen parameter dataclasses; the scenario loader turns an
``InvalidField`` into one line naming the file and the key path."""

from __future__ import annotations

import math

from ..errors import InvalidField


def _values(x) -> list:
    if isinstance(x, (tuple, list)):
        return [v for item in x for v in _values(item)]
    return [x]


def finite(obj, *names: str) -> None:
    for name in names:
        for v in _values(getattr(obj, name)):
            if isinstance(v, float) and not math.isfinite(v):
                raise InvalidField(name, f"must be finite, got {v}")


def positive(obj, *names: str) -> None:
    finite(obj, *names)
    for name in names:
        for v in _values(getattr(obj, name)):
            if not v > 0:
                raise InvalidField(name, f"must be > 0, got {getattr(obj, name)}")


def nonnegative(obj, *names: str) -> None:
    finite(obj, *names)
    for name in names:
        for v in _values(getattr(obj, name)):
            if not v >= 0:
                raise InvalidField(name, f"must be ≥ 0, got {getattr(obj, name)}")


def at_most(obj, name: str, limit: float) -> None:
    for v in _values(getattr(obj, name)):
        if v > limit:
            raise InvalidField(name, f"must be ≤ {limit:g}, got {v}")
