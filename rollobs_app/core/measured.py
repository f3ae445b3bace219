"""Measurements read from a log instead of simulated: the steering U(t) and the boundary
measurements Y1(t), Y2(t) of one run, between samples by linear interpolation
(docs/logs.md). A ``Problem`` with ``measured`` set has no plant: its estimator and
observer step on these, with the same code as on a simulated plant.
"""

from __future__ import annotations

import dataclasses

import numpy as np

Array = np.ndarray


@dataclasses.dataclass(frozen=True, slots=True, eq=False)
class Measured:
    """Samples at increasing times ``t`` (n,): U (n, nU), Y1 and Y2 (n, nz). Held
    constant before the first sample and after the last."""

    t: Array
    U: Array
    Y1: Array
    Y2: Array

    def __post_init__(self) -> None:
        n = len(self.t)
        if n < 2 or np.any(np.diff(self.t) <= 0):
            raise ValueError("a log needs at least two samples at increasing times")
        for name in ("U", "Y1", "Y2"):
            if getattr(self, name).shape[0] != n:
                raise ValueError(f"{name} has {getattr(self, name).shape[0]} samples, t has {n}")

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0])

    def _at(self, series: Array, t: float) -> Array:
        """``series`` at time t (linear between samples), as a batch of one: (1, n)."""
        k = int(np.clip(np.searchsorted(self.t, t, side="right") - 1, 0, len(self.t) - 2))
        w = min(max((t - self.t[k]) / (self.t[k + 1] - self.t[k]), 0.0), 1.0)
        return ((1.0 - w) * series[k] + w * series[k + 1])[None, :]

    def inputs(self, t: float) -> tuple[Array, Array]:
        """U(t) and its rate (the slope of the sample interval): ``Problem.inputs``."""
        k = int(np.clip(np.searchsorted(self.t, t, side="right") - 1, 0, len(self.t) - 2))
        rate = (self.U[k + 1] - self.U[k]) / (self.t[k + 1] - self.t[k])
        return self._at(self.U, t), rate[None, :]

    def read(self, t: float) -> tuple[Array, Array]:
        """Y1(t), Y2(t), each (1, nz)."""
        return self._at(self.Y1, t), self._at(self.Y2, t)
