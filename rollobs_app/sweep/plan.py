"""The grid of a sweep: ``--vary KEY=START:STOP:log|lin:N`` values and their product."""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Sequence

import numpy as np

from ..errors import ScenarioError
from ..scenario import Variation
from ..scenario.runs import split_key


@dataclasses.dataclass(frozen=True, slots=True)
class Vary:
    """One ``--vary KEY=START:STOP:log|lin:N``."""

    key: str
    values: tuple[float, ...]


def parse_vary(text: str) -> Vary:
    """``KEY=START:STOP:log|lin:N`` → N values from START to STOP (both included),
    evenly spaced (lin) or geometrically (log, both ends > 0). N = 1 gives START."""
    key, sep, spec = text.partition("=")
    parts = spec.split(":")
    if not sep or not key.strip() or len(parts) != 4:
        raise ScenarioError(f"--vary {text}: expected KEY=START:STOP:log|lin:N")
    start_s, stop_s, kind, n_s = parts
    try:
        start, stop = float(start_s), float(stop_s)
    except ValueError:
        raise ScenarioError(f"--vary {text}: START and STOP must be numbers") from None
    if not (math.isfinite(start) and math.isfinite(stop)):
        raise ScenarioError(f"--vary {text}: START and STOP must be finite")
    try:
        n = int(n_s)
    except ValueError:
        raise ScenarioError(f"--vary {text}: N must be an integer, got {n_s!r}") from None
    if n < 1:
        raise ScenarioError(f"--vary {text}: N must be ≥ 1")
    if kind not in ("lin", "log"):
        raise ScenarioError(f"--vary {text}: spacing must be log or lin, got {kind!r}")
    if kind == "log" and (start <= 0 or stop <= 0):
        raise ScenarioError(f"--vary {text}: log spacing needs START, STOP > 0")
    split_key(key.strip())
    return Vary(key.strip(), spaced(start, stop, n, kind == "log"))


def spaced(start: float, stop: float, n: int, log: bool) -> tuple[float, ...]:
    """n values from start to stop (both included; n = 1 gives start), evenly or
    geometrically spaced, each rounded to 12 significant digits: 5:500:log:3 gives
    50, not 49.99999999999999, and so does the TOML a value is saved in."""
    if n == 1:
        return (float(start),)
    values = np.geomspace(start, stop, n) if log else np.linspace(start, stop, n)
    return tuple(float(f"{v:.12g}") for v in values)


def grid(varies: Sequence[Vary]) -> list[Variation]:
    """The full grid: every combination, the last ``--vary`` varying fastest."""
    keys = [v.key for v in varies]
    if len(set(keys)) != len(keys):
        raise ScenarioError(f"--vary: a key is given twice ({', '.join(keys)})")
    return [dict(zip(keys, combo)) for combo in itertools.product(*(v.values for v in varies))]
