"""What is derived from a run's state, and the ``Trajectory`` that holds it.

    ‖(X, z)‖   = sqrt(|X|² + ∫₀¹ |z(ξ)|² dξ)                      norm_true, norm_hat, norm_err
    V          = ½ X̃ᵀ P X̃ + (γ/2) ∫₀¹ e^{−αξ} |z̃(ξ)|² dξ          lyapunov_V (eq:LyapReg)
    pe_level   = λ_min((1/T_w) ∫_{t−T_w}^t phi_f phi_fᵀ / (1 + |phi_f|²) dt')

(docs/model.md, sections 3 and 4). ``Outputs`` holds the grids and weights of one
problem; a retune makes a new one, so samples are derived with the grids they were
taken on.
"""

from __future__ import annotations

import dataclasses
import re
from typing import Any

import numpy as np

from . import records as rec
from .problem import Event

Array = np.ndarray
SCALAR_SERIES = ("norm_true", "norm_hat", "norm_err", "pe_level", "lyapunov_V")
# what depends on the observer (an observer variant's run has its own of these; the
# plant's series and the measurements are the main run's)
ESTIMATES = (
    "X_hat",
    "theta_hat",
    "K1z_hat",
    "norm_hat",
    "norm_err",
    "pe_level",
    "lyapunov_V",
    "phi_f",
    "z_hat",
    "Y1_hat",
    "Y2_hat",
)
RAW_ONLY = ("z_state", "z_hat_state", "pe_gram")  # raw keys that are no output themselves
DERIVED_FROM = ("t", "X", "X_hat", *RAW_ONLY)  # the raw keys ``Outputs.derive`` reads


class Outputs:
    """Derives the outputs from raw states on the grids T (plant) and T_hat (observer)."""

    def __init__(self, T, T_hat, P: Array, gamma_V: float) -> None:
        self.T, self.T_hat, self.P, self.gamma_V = T, T_hat, P, gamma_V
        self.onto = T.onto(T_hat)  # ẑ onto the plant's grid, where z̃ = z − ẑ is taken

    def record(self) -> rec.OutputGrids:
        """What ``derive`` reads of the grids, for the compiled engine (``records.OutputGrids``)."""
        T, Th = self.T, self.T_hat
        f, i = rec.floats, (lambda a: np.array(a, dtype=np.int64, order="C"))  # noqa: E731
        onto = T.to_out if self.onto is None else self.onto  # None: the same grid (a stand-in, not read)
        (D, O), (Dh, Oh), (Dl, Ol) = T.flat_gram(T.G_plain), Th.flat_gram(Th.G_plain), T.flat_gram(T.G_lyap)
        return rec.OutputGrids(
            D=f(D),
            O=f(O),
            Dh=f(Dh),
            Oh=f(Oh),
            Dl=f(Dl),
            Ol=f(Ol),
            onto_idx=i(onto.idx),
            onto_w=f(onto.w),
            out_idx=i(T.to_out.idx),
            out_w=f(T.to_out.w),
            outh_idx=i(Th.to_out.idx),
            outh_w=f(Th.to_out.w),
            P=f(self.P),
            gamma=float(self.gamma_V),
            same=self.onto is None,
        )

    def derive(self, raw: dict[str, Array], fields: set[str] | None = None) -> dict[str, Array]:
        """The outputs from ``raw`` states (``Simulation.raw``, or such samples stacked
        in time before the batch axis). ``fields``: only these outputs (and t), None:
        all. A diverging run's last states may overflow here: inf is then the honest
        value."""
        with np.errstate(over="ignore", invalid="ignore"):
            return self._derive(raw, fields)

    def _derive(self, raw: dict[str, Array], fields: set[str] | None) -> dict[str, Array]:
        def want(key: str) -> bool:
            return fields is None or key in fields

        out = {k: v for k, v in raw.items() if k not in RAW_ONLY and (want(k) or k == "t")}
        if "z_hat_state" not in raw:  # derived already (by the compiled engine)
            return out
        z_hat, X_hat = raw["z_hat_state"], raw["X_hat"]
        if want("norm_hat"):
            out["norm_hat"] = np.sqrt((X_hat**2).sum(-1) + self.T_hat.quadratic(z_hat, self.T_hat.G_plain))
        if want("pe_level"):
            out["pe_level"] = np.linalg.eigvalsh(raw["pe_gram"])[..., 0]
        if want("z_hat"):
            out["z_hat"] = self.T_hat.profile(z_hat)
        if "z_state" not in raw:  # no plant (a measured log): nothing to compare with
            return out
        z, X = raw["z_state"], raw["X"]
        T = self.T
        if want("norm_true"):
            out["norm_true"] = np.sqrt((X**2).sum(-1) + T.quadratic(z, T.G_plain))
        if want("norm_err") or want("lyapunov_V"):
            X_err = X - X_hat
            z_err = z - (z_hat if self.onto is None else self.onto(z_hat))
            q_err, q_lyap = T.quadratic(z_err, T.G_plain, T.G_lyap)
            if want("norm_err"):
                out["norm_err"] = np.sqrt((X_err**2).sum(-1) + q_err)
            if want("lyapunov_V"):
                PX = (self.P @ X_err[..., None])[..., 0]
                out["lyapunov_V"] = 0.5 * (X_err * PX).sum(-1) + 0.5 * self.gamma_V * q_lyap
        if want("z"):
            out["z"] = T.profile(z)
        return out


@dataclasses.dataclass(slots=True, kw_only=True)
class Trajectory:
    """Named time series of one run at its output rate (arrays with time first)."""

    t: Array  # (n,)
    data: dict[str, Array]  # name → (n, ...): X, X_hat, U, theta, theta_hat, K1z, ..., z, z_hat
    xi: Array  # (n_xi,) output grid of the profiles
    names: dict[str, tuple[str, int | None]] | None = None  # series name → (array, column or None)
    events: list[Event] = dataclasses.field(default_factory=list)
    scenario: Any = None  # the Scenario (or None for a bare Problem)
    status: str = "finished"
    message: str = ""
    variants: dict[str, Trajectory] = dataclasses.field(default_factory=dict)  # name → an observer variant's run

    def __getattr__(self, name: str) -> Array:
        try:
            return self.data[name]
        except KeyError:
            raise AttributeError(name) from None

    def series(self) -> dict[str, Array]:
        """The scalar series by name (t first), as the CSV export writes them."""
        out = {"t": self.t}
        names = self.names or generic_names(self.data)
        for name, (array, col) in names.items():
            if array in self.data:  # (a run on a measured log has no truth)
                out[name] = self.data[array] if col is None else self.data[array][:, col]
        for variant, tr in self.variants.items():  # its estimates, the column names suffixed
            for name, (array, col) in names.items():
                if array in ESTIMATES and array in tr.data:
                    out[f"{name}__{column_suffix(variant)}"] = tr.data[array] if col is None else tr.data[array][:, col]
        return out

    def scenario_at(self, t: float):
        """The scenario with every event up to time t applied (parameter values over time)."""
        sc = self.scenario
        for e in self.events:
            if e.t <= t:
                sc = sc.edit(e.key, e.value, t=e.t)
        return sc


def column_suffix(name: str) -> str:
    """An observer variant's name as a column suffix: runs of other characters than
    letters and digits as one ``_`` ("Γ ×10" → "Γ_10")."""
    return re.sub(r"\W+", "_", name).strip("_")


def generic_names(data: dict[str, Array]) -> dict[str, tuple[str, int | None]]:
    """Series names of a system that names none: ``X_1``, ``X_hat_1``, …, then the scalars."""
    names: dict[str, tuple[str, int | None]] = {}
    for array in ("X", "X_hat", "U", "theta", "theta_hat", "K1z", "K1z_hat", "Y1", "Y2"):
        if array not in data:  # (a run on a measured log has no truth)
            continue
        for col in range(data[array].shape[1]):
            names[f"{array}_{col + 1}"] = (array, col)
    return names | {name: (name, None) for name in SCALAR_SERIES}
