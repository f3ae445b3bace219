"""The pieces of a step that are not the model: the ϑ-method matrices of the lumped
ODEs, the exponentially fitted quadrature of the tyre forces, and the choice of
substeps from a local error estimate (docs/model.md, "Numerical schemes").

Orders: the characteristics scheme is order 2, the upwind scheme order 1; both are
measured on the whole cascade in ``tests/test_simulation.py``.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from . import records as rec

Array = np.ndarray


def largest_power_of_two_dividing(m: int) -> int:
    return m & -m


class VarthetaMatrices:
    """For each substep count k (a power of two up to ``kmax``) and h = Δt/k:

    * the observer ODE dX̂/dt = Ac X̂ + g by the ϑ-method,
      X̂1 = (I − ϑhAc)⁻¹ (I + (1 − ϑ)hAc) X̂0 + (I − ϑhAc)⁻¹ ∫g  → ``observer[k]``;
    * the plant ODE dX/dt = A1 X + G1 F by the trapezoidal rule,
      X1 = (I − ½hA1)⁻¹ ((I + ½hA1) X0 + G1 ∫F)                → ``plant[k]``.
    """

    def __init__(self, A1: Array, Ac: Array, h: float, kmax: int, vartheta: float) -> None:
        eye = np.eye(A1.shape[-1])
        self.observer: dict[int, tuple[Array, Array]] = {}
        self.plant: dict[int, tuple[Array, Array]] = {}
        k = 1
        while k <= kmax:
            hk = h / k
            M = np.linalg.inv(eye - vartheta * hk * Ac)
            self.observer[k] = (M @ (eye + (1.0 - vartheta) * hk * Ac), M)
            self.plant[k] = (np.linalg.inv(eye - 0.5 * hk * A1), eye + 0.5 * hk * A1)
            k *= 2

    def record(self, B: int) -> rec.Theta:
        """The matrices of B members by level log2(k), as the compiled engine takes them
        (``records.Theta``: each (B, levels, nX, nX))."""
        nX = self.observer[1][0].shape[-1]
        M = lambda d, i: np.stack([rec.batched(d[k][i], B, (nX, nX)) for k in sorted(d)], 1)  # noqa: E731
        return rec.Theta(M(self.observer, 0), M(self.observer, 1), M(self.plant, 0), M(self.plant, 1))


def fitted_weights(x: Array, h: float) -> tuple[Array, Array]:
    """Weights of ∫₀ʰ F ≈ w0 F(0) + w1 F(h) that are exact for F = α + β e^{x t/h}:
    w1 = h φ2(x)/φ1(x), w0 = h φ1(x) − w1 eˣ, with φ1 = exprel, φ2(x) = (eˣ − 1 − x)/x².
    For x → 0 they tend to the trapezoidal rule's h/2, h/2."""
    x = np.where(np.abs(x) < 1e-5, 1e-5, x)  # the weights' relative change there is < 2e-6
    em1 = np.expm1(x)
    phi1 = em1 / x
    w1 = h * (phi1 - 1.0) / (x * phi1)
    return h * phi1 - w1 * (em1 + 1.0), w1


def fitted_integral(h: float, a: Array, C0: Array, C1: Array, r0: Array | None, r1: Array | None) -> Array:
    """∫ over the step of Σ_j C_ij(t) + r(t), exact when C_ij = α + β e^{a_j t}
    (the patch's relaxation, stiff in the paper's first milliseconds), the
    trapezoidal rule for r. a (B, nz); C (B, nz, nz)."""
    w0, w1 = fitted_weights(a * h, h)
    out = (w0[..., None, :] * C0 + w1[..., None, :] * C1).sum(axis=-1)
    return out if r0 is None else out + 0.5 * h * (r0 + r1)


def substep_counts(err: Array | None, k_last: Array, tol: float, kmax: int, B: int) -> Array:
    """Substeps k (a power of two dividing m) of each member for this step, from the
    local error estimate ``err`` of its last substep (Heun against its Euler
    predictor, O(h²)): the smallest k that brings it under ``tol``. Fast transients,
    such as the paper's initial relaxation at 1200 1/s, get up to ``kmax`` substeps;
    smooth phases one. Each member of a batch chooses as it would alone."""
    if kmax == 1 or tol == math.inf:
        return np.ones(B, dtype=int)
    if err is None:  # the first step: start small, as adaptive integrators do
        return np.full(B, kmax)
    need = err * (k_last**2 / tol)  # k² ≥ need, k a power of two
    return np.minimum(2.0 ** np.ceil(0.5 * np.log2(np.maximum(need, 1.0))), kmax).astype(int)


def pick(mask: Array, a, b):
    """Per batch member: ``a`` where ``mask`` (B,) holds, else ``b``, through the
    dicts, tuples, lists (one item per member), dataclasses and arrays (leading axis B)
    of a step's state."""
    if isinstance(a, dict):
        return {key: pick(mask, a[key], b[key]) for key in a}
    if isinstance(a, tuple):
        return tuple(pick(mask, x, y) for x, y in zip(a, b))
    if isinstance(a, list):
        return [x if m else y for m, x, y in zip(mask, a, b)]
    if dataclasses.is_dataclass(a):
        return type(a)(**{f.name: pick(mask, getattr(a, f.name), getattr(b, f.name)) for f in dataclasses.fields(a)})
    if isinstance(a, np.ndarray) and a.ndim and a.shape[0] == len(mask):
        return np.where(mask.reshape((-1,) + (1,) * (a.ndim - 1)), a, b)
    return a
