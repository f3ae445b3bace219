"""The dashboard's view of a model's outputs (docs/architecture.md, "Models"): the
columns of the plot ring (and its CSV download), what a pin and an observer variant
keep of them, and which columns hold each of the model's arrays. One ``Layout`` per
model, derived from its ``Column``s; nothing here names a state, input or patch."""

from __future__ import annotations

import numpy as np

from ..core.outputs import ESTIMATES
from ..models.base import Model

# the arrays a pin keeps of a run, in this order, after t: θ and θ̂, the observer's error,
# and the measurements with what the observer predicts (a pin's innovation, on a log)
PINNED = ("theta", "theta_hat", "norm_err", "Y1", "Y2", "Y1_hat", "Y2_hat")


class Layout:
    """``columns``: t, then every column of the model, in its order (the ring's row);
    ``col``: name → index there; ``names(key)``: the columns of one array, by index."""

    def __init__(self, model: Model) -> None:
        self.model = model
        self.columns = ("t", *(c.name for c in model.columns))
        self.col = {name: i for i, name in enumerate(self.columns)}
        self._from_sample = [(c.key, c.index) for c in model.columns]
        by_key: dict[str, list] = {}
        for c in model.columns:
            by_key.setdefault(c.key, []).append(c)
        self._names = {k: tuple(c.name for c in sorted(cs, key=lambda c: c.index or 0)) for k, cs in by_key.items()}
        self._idx = {k: [self.col[n] for n in names] for k, names in self._names.items()}
        self.nz = len(model.patches)
        self.pin_columns = ("t", *(n for key in PINNED for n in self.names(key)))
        self.pin_idx = [self.col[c] for c in self.pin_columns]
        # the columns an observer variant has of its own (``run --export`` writes them
        # suffixed ``__<name>``): its estimates, not the plant's
        self.variant_columns = tuple(c.name for c in model.columns if c.key in ESTIMATES)
        self.variant_idx = [self.col[c] for c in self.variant_columns]
        self.pose = self.names("pose")  # (heading, x, y) of a model with a planar pose, else ()

    def names(self, key: str) -> tuple[str, ...]:
        """The columns that hold array ``key`` of a sample, by its index (a series is one)."""
        return self._names.get(key, ())

    def idx(self, key: str) -> list[int]:
        """Their indices in a ring row (made once: the live run reads them per sample)."""
        return self._idx.get(key, [])

    def row_of(self, sample: dict[str, np.ndarray], member: int = 0) -> np.ndarray:
        """One ring row from a ``Simulation.sample()`` (of batch ``member``); what the run
        has not (the truth, on a log) is NaN, a pose the run has not is 0 (the origin)."""
        row = np.full(len(self.columns), np.nan)
        row[0] = sample["t"][member]
        for i, (key, col) in enumerate(self._from_sample, start=1):
            if key in sample:
                v = sample[key][member]
                row[i] = v if col is None else v[col]
            elif key == "pose":
                row[i] = 0.0
        return row


_LAYOUTS: dict[int, tuple[Model, Layout]] = {}


def layout(model: Model) -> Layout:
    """The ``Layout`` of ``model`` (made once per model object)."""
    got = _LAYOUTS.get(id(model))
    if got is None or got[0] is not model:
        got = _LAYOUTS[id(model)] = (model, Layout(model))
    return got[1]
