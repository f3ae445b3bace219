"""Filters and the gradient adaptive law with integral cost (Section 3.1, Theorem 3.1).

    Z1 = 1ᵀY1,  Z2 = 1ᵀY2,  phi = −Λ Σ(h2⁻¹(Y1)) Λ⁻¹ Y1  (the regressor, eq:sssss3)
    dζ1/dt = −ϱ(ζ1 − Z1),  dζ2/dt = −ϱ ζ2 + Z2,  dphi_f/dt = −ϱ phi_f + phi (eq:filters)
    dR/dt  = −ψ R + phi_f phi_fᵀ / (1 + |phi_f|²)                          (eq:RQ)
    dQ/dt  = −ψ Q − (Z1 − ζ1 − ζ2) phi_f / (1 + |phi_f|²)
    dθ̂/dt  = −Γ (R θ̂ + Q)                                                  (eq:dottheta)

The estimator is a cascade driven by the measurements, which are known at both
ends of a step. Each stage is linear in its own state, so the ϑ-method is explicit:
ϑ = ½ is the trapezoidal rule (order 2, A-stable for any gain), ϑ = 0 explicit Euler.
The stages that share a rate are stepped together: (ζ1, ζ2, phi_f) at ϱ, (R, Q) at ψ.
Shapes: batch B first; θ̂ (B, nz), R (B, nz, nz).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .system import mv

Array = np.ndarray


@dataclasses.dataclass(slots=True)
class EstimatorState:
    filters: Array  # (B, 2 + nz): ζ1, ζ2, phi_f
    RQ: Array  # (B, nz² + nz): R row by row, then Q
    theta_hat: Array  # (B, nz)
    P: Array  # (B, nz, nz) phi_f phi_fᵀ / (1 + |phi_f|²), the input of R
    p: Array  # (B, nz) phi_f / (1 + |phi_f|²), in the input of Q

    @property
    def zeta(self) -> Array:
        """ζ = ζ1 + ζ2, (B, 1)."""
        return self.filters[:, 0:1] + self.filters[:, 1:2]

    @property
    def phi_f(self) -> Array:
        return self.filters[:, 2:]

    @property
    def R(self) -> Array:
        B, nz = self.theta_hat.shape
        return self.RQ[:, : nz * nz].reshape(B, nz, nz)

    @property
    def Q(self) -> Array:
        return self.RQ[:, self.theta_hat.shape[1] ** 2 :]


def normalised(phi_f: Array) -> tuple[Array, Array]:
    """phi_f phi_fᵀ / (1 + |phi_f|²) and phi_f / (1 + |phi_f|²)."""
    p = phi_f / (1.0 + (phi_f * phi_f).sum(axis=-1, keepdims=True))
    return p[..., :, None] * phi_f[..., None, :], p


class Estimator:
    """Gains ϱ, ψ (B, 1) and Γ (B, nz, nz); ``step`` advances the cascade over h."""

    def __init__(self, rho: Array, psi: Array, Gamma: Array, vartheta: float) -> None:
        self.rho, self.psi, self.Gamma, self.vartheta = rho, psi, Gamma, vartheta
        self.nz = Gamma.shape[-1]
        self._eye = np.eye(self.nz)
        self._coef: dict[float, tuple] = {}

    def initial(self, theta_hat0: Array) -> EstimatorState:
        B, nz = self.Gamma.shape[0], self.nz
        return EstimatorState(
            np.zeros((B, 2 + nz)),
            np.zeros((B, nz * nz + nz)),
            np.broadcast_to(np.asarray(theta_hat0, float), (B, nz)).copy(),
            np.zeros((B, nz, nz)),
            np.zeros((B, nz)),
        )

    def filter_input(self, Z1: Array, Z2: Array, phi: Array) -> Array:
        """The inputs of (ζ1, ζ2, phi_f): (ϱ Z1, Z2, phi), (B, 2 + nz)."""
        return np.concatenate([self.rho * Z1, Z2, phi], axis=-1)

    def _coefficients(self, h: float) -> tuple:
        """ϑ-method for dx/dt = −c x + u: x1 = α x0 + β0 u0 + β1 u1."""
        if h not in self._coef:
            th = self.vartheta

            def coef(c):
                den = 1.0 + th * c * h
                return (1.0 - (1.0 - th) * c * h) / den, (1.0 - th) * h / den, th * h / den

            self._coef[h] = coef(self.rho), coef(self.psi), (1.0 - th) * h * self.Gamma, th * h * self.Gamma
        return self._coef[h]

    def step(self, s: EstimatorState, u0: Array, u1: Array, Z1: tuple[Array, Array], h: float) -> EstimatorState:
        """Advance over h. u0, u1: ``filter_input`` at both ends; Z1 (B, 1) at both ends."""
        (fa, fb0, fb1), (ga, gb0, gb1), G0, G1 = self._coefficients(h)
        B, nz = s.filters.shape[0], self.nz
        filters = fa * s.filters + fb0 * u0 + fb1 * u1
        phi_f = filters[:, 2:]
        P1, p1 = normalised(phi_f)
        zeta1 = filters[:, 0:1] + filters[:, 1:2]
        g0 = np.concatenate([s.P.reshape(B, nz * nz), -(Z1[0] - s.zeta) * s.p], axis=-1)
        g1 = np.concatenate([P1.reshape(B, nz * nz), -(Z1[1] - zeta1) * p1], axis=-1)
        RQ = ga * s.RQ + gb0 * g0 + gb1 * g1
        R, Q = RQ[:, : nz * nz].reshape(B, nz, nz), RQ[:, nz * nz :]
        # (I + ϑhΓR1) θ̂1 = θ̂0 − (1 − ϑ)hΓ(R0 θ̂0 + Q0) − ϑhΓ Q1
        if self.vartheta == 0.5:  # G0 == G1
            rhs = s.theta_hat - mv(G1, mv(s.R, s.theta_hat) + s.Q + Q)
        else:
            rhs = s.theta_hat - mv(G0, mv(s.R, s.theta_hat) + s.Q) - mv(G1, Q)
        theta_hat = rhs if self.vartheta == 0.0 else solve(self._eye + G1 @ R, rhs)
        return EstimatorState(filters, RQ, theta_hat, P1, p1)


def solve(A: Array, b: Array) -> Array:
    """A x = b over leading batch axes; Cramer's rule for 2 × 2 (cheap), else LAPACK."""
    if A.shape[-1] != 2:
        return np.linalg.solve(A, b[..., None])[..., 0]
    adj = A[..., ::-1, ::-1].swapaxes(-1, -2) * np.array([[1.0, -1.0], [-1.0, 1.0]])  # [[e, −c], [−d, a]]
    det = A[..., 0, 0] * A[..., 1, 1] - A[..., 0, 1] * A[..., 1, 0]
    return mv(adj, b) / det[..., None]
