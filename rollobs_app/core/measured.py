"""Measurements read from a log instead of simulated: the steering U(t) and the boundary
measurements Y1(t), Y2(t) of one run, between samples by linear interpolation
(docs/logs.md). A ``Problem`` with ``measured`` set has no plant: its estimator and
observer step on these, with the same code as on a simulated plant.

The steering rate dU/dt is the log's own where it has one; else it is derived, by
central differences at the samples (second order; one-sided, first order, at the two
ends), then interpolated linearly. Only what the observer predicts the sensors read
(Ŷ2, the innovation) uses it: the estimator and the observer take U alone.
"""

from __future__ import annotations

import bisect
import dataclasses

import numpy as np

from . import records as rec

Array = np.ndarray


@dataclasses.dataclass(frozen=True, slots=True, eq=False)
class Measured:
    """Samples at increasing times ``t`` (n,): U (n, nU), Y1 and Y2 (n, nz). Held
    constant before the first sample and after the last."""

    t: Array
    U: Array
    Y1: Array
    Y2: Array
    U_rate: Array | None = None  # (n, nU) dU/dt at the samples (None: derived from U)
    batch: int = 1  # members that read it: observer variants on one log (Problem.on_log)
    _times: list = dataclasses.field(init=False, repr=False)  # t as floats, for bisect
    _last: list = dataclasses.field(init=False, repr=False)  # [t, k, w] of the last lookup

    def __post_init__(self) -> None:
        n = len(self.t)
        if n < 2 or np.any(np.diff(self.t) <= 0):
            raise ValueError("a log needs at least two samples at increasing times")
        if self.U_rate is None:
            object.__setattr__(self, "U_rate", np.gradient(self.U, self.t, axis=0))
        for name in ("U", "Y1", "Y2", "U_rate"):
            if getattr(self, name).shape[0] != n:
                raise ValueError(f"{name} has {getattr(self, name).shape[0]} samples, t has {n}")
        object.__setattr__(self, "_times", [float(x) for x in self.t])
        object.__setattr__(self, "_last", [None, 0, 0.0])

    def record(self) -> rec.Log:
        """The log as the compiled engine reads it (``records.Log``)."""
        f = rec.floats
        return rec.Log(True, f(self.t), f(self.U), f(self.U_rate), f(self.Y1), f(self.Y2))

    @staticmethod
    def no_record(nU: int, nz: int) -> rec.Log:
        """The record of a run with a plant, no log (not read)."""
        return rec.Log(False, np.zeros(2), np.zeros((2, nU)), np.zeros((2, nU)), np.zeros((2, nz)), np.zeros((2, nz)))

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0])

    def _where(self, t: float) -> tuple[int, float]:
        """The sample interval [k, k+1] that holds t, and t's weight w in it (in [0, 1])."""
        last = self._last
        if t != last[0]:
            times = self._times
            k = min(max(bisect.bisect_right(times, t) - 1, 0), len(times) - 2)
            last[:] = t, k, min(max((t - times[k]) / (times[k + 1] - times[k]), 0.0), 1.0)
        return last[1], last[2]

    def _at(self, series: Array, t: float) -> Array:
        """``series`` at time t (linear between samples), once per member: (batch, n)."""
        k, w = self._where(t)
        row = ((1.0 - w) * series[k] + w * series[k + 1])[None, :]
        return row if self.batch == 1 else np.repeat(row, self.batch, axis=0)

    def inputs(self, t: float) -> tuple[Array, Array]:
        """U(t) and dU/dt (t): ``Problem.inputs``."""
        return self._at(self.U, t), self._at(self.U_rate, t)

    def read(self, t: float) -> tuple[Array, Array]:
        """Y1(t), Y2(t), each (1, nz)."""
        return self._at(self.Y1, t), self._at(self.Y2, t)
