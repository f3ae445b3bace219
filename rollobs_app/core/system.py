"""The ODE-PDE class of the paper (``eq:originalSystems``), validated on construction.

    dX/dt          = A1 X + G1 K1[z] + G1 Θ Σ(v) K2[z] + G1 h1(v)
    ∂z/∂t + Λ ∂z/∂ξ = Θ Σ(v) z + h2(v),   z(0, t) = 0,   ξ ∈ [0, 1]
    v              = A2 X + G2 U                                   (eq:relVel)
    K1[z] = ∫ K1(ξ) z(ξ) dξ + K2 z(1),   K2[z] = ∫ K3(ξ) z(ξ) dξ     (eq:operatorK_1/2)

Every array field may carry one leading batch axis B (``simulate_batch`` stacks
systems that way); the callables must broadcast over it. ``Sigma`` returns the
diagonal of Σ(v), shape (..., nz), when ``sigma_diagonal`` is true, else the full
matrix (..., nz, nz).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

from ..errors import SystemDataError
from . import records as rec

Array = np.ndarray
VecFn = Callable[[Array], Array]


def _identity(v: Array) -> Array:
    return v


def mv(A: Array, x: Array) -> Array:
    """Matrix-vector product over any leading batch axes: (..., n, m) · (..., m) → (..., n)."""
    if A.ndim == 2:  # one matrix for every member: a plain product, cheaper
        return x @ A.T
    return (A @ x[..., None])[..., 0]


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class CompiledForm:
    """How a ``System`` opts in to the compiled engine (``core.compiled``): its
    nonlinearities said in the engine's vocabulary, each array (nz,) or (B, nz):

        Σ_i(v) = −s_i |v_i| / μ_i(v_i),   μ_i(v) = μc_i + (μs_i − μc_i) exp(−|v / vs_i|^α_i)
        h1(v) = h1 v (componentwise; None: no h1)
        h2(v) = c v,   h2⁻¹(y) = c_inv y,   h2'(v) = c
        pose: ``planar_pose(pose)``'s body matrix, (3, 1 + nX) or (B, 3, 1 + nX) (None: no pose)

    K3 needs no word here: the kernels take 𝒦2 through the transport grid's weights, as
    𝒦1. ``System`` checks on construction that the form agrees with the Python callables,
    so the two engines run one model."""

    s: Array
    mu_c: Array
    mu_s: Array
    v_s: Array
    c: float
    c_inv: float
    alpha: Array | float = 1.0  # the Stribeck exponent (1: exp(−|v / vs|), bit for bit)
    h1: Array | None = None  # the coefficient of a linear h1(v) = h1 v
    pose: Array | None = None  # the body matrix of ``planar_pose``

    def sigma(self, v: Array) -> Array:
        mu = self.mu_c + (self.mu_s - self.mu_c) * np.exp(-(np.abs(v / self.v_s) ** self.alpha))
        return -self.s * np.abs(v) / mu

    def record(self, B: int, nz: int, rest: bool) -> rec.Form:
        """The form of B members as the compiled engine takes it (``records.Form``); ``rest``:
        the drive has a part beyond 𝒦1[z] (the System has K3 or h1)."""
        names = ("s", "mu_c", "mu_s", "v_s", "alpha")
        s, mu_c, mu_s, v_s, alpha = (rec.batched(getattr(self, n), B, (nz,)) for n in names)
        h1 = rec.batched(0.0 if self.h1 is None else self.h1, B, (nz,))
        return rec.Form(
            s=s, mu_c=mu_c, mu_s=mu_s, v_s=v_s, alpha=alpha, c=float(self.c), c_inv=float(self.c_inv), h1=h1, rest=rest
        )


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class System:
    A1: Array  # (nX, nX)
    A2: Array  # (nz, nX)
    G1: Array  # (nX, nz)
    G2: Array  # (nz, nU)
    Lambda: Array  # (nz,) diagonal of Λ, transport speeds [1/s], > 0
    Sigma: VecFn  # v (..., nz) → diag Σ(v) (..., nz), or Σ(v) (..., nz, nz)
    K1: Callable[[Array], Array]  # ξ (n,) → K1(ξ) (n, nz, nz) [or (B, n, nz, nz)]
    K2: Array | None = None  # (nz, nz); None means 0
    K3: Callable[[Array], Array] | None = None  # like K1; None means 0
    h1: VecFn | None = None  # v → h1(v) (..., nz); None means 0
    h2: VecFn = _identity  # v → h2(v), invertible
    h2_inv: VecFn = _identity  # Y1 → v
    dh2: Callable[[Array], Array] | None = None  # v → h2'(v): (..., nz) if componentwise, else (..., nz, nz); None: 1
    sigma_diagonal: bool = True
    pose: Callable[[Array, Array], Array] | None = None  # (X, pose) → d pose/dt, display only
    names: dict[str, tuple[str, int]] | None = None  # series name → (array, column)
    compiled: CompiledForm | None = None  # the opt-in to the compiled engine (None: NumPy only)

    def __post_init__(self) -> None:
        for name in ("A1", "A2", "G1", "G2", "Lambda", "K2"):
            value = getattr(self, name)
            if value is None:
                continue
            arr = np.asarray(value, dtype=float)
            if not np.all(np.isfinite(arr)):
                raise SystemDataError(f"{name} has non-finite entries")
            object.__setattr__(self, name, arr)
        nX = self.A1.shape[-1]
        nz = self.Lambda.shape[-1]
        nU = self.G2.shape[-1]
        expect = {"A1": (nX, nX), "A2": (nz, nX), "G1": (nX, nz), "G2": (nz, nU), "K2": (nz, nz)}
        for name, shape in expect.items():
            value = getattr(self, name)
            if value is not None and value.shape[-2:] != shape:
                raise SystemDataError(f"{name} has shape {value.shape}, expected (..., {shape[0]}, {shape[1]})")
        if np.any(self.Lambda <= 0):
            raise SystemDataError(f"Lambda must be positive, got {self.Lambda}")
        probe_xi = np.linspace(0.0, 1.0, 5)
        for name in ("K1", "K3"):
            fn = getattr(self, name)
            if fn is None:
                continue
            k = np.asarray(fn(probe_xi), dtype=float)
            if k.shape[-3:] != (5, nz, nz) or not np.all(np.isfinite(k)):
                raise SystemDataError(f"{name}(xi) must give finite (n, {nz}, {nz}) values, got shape {k.shape}")
        v = np.full(self.Lambda.shape, 0.1)
        s = np.asarray(self.Sigma(v))
        want = v.shape if self.sigma_diagonal else v.shape + (nz,)
        if s.shape != want:
            raise SystemDataError(f"Sigma(v) has shape {s.shape}, expected {want}")
        if self.h1 is not None and np.asarray(self.h1(v)).shape != v.shape:
            raise SystemDataError("h1(v) must have the shape of v")
        if not np.allclose(self.h2_inv(self.h2(v)), v):
            raise SystemDataError("h2_inv is not the inverse of h2")
        if self.compiled is not None:
            self._check_compiled(v)

    def _check_compiled(self, v: Array) -> None:
        c = self.compiled
        if (self.pose is None) != (c.pose is None):
            raise SystemDataError("a compiled form has a pose matrix exactly when the System has a pose")
        if (self.h1 is None) != (c.h1 is None):
            raise SystemDataError("a compiled form has an h1 coefficient exactly when the System has an h1")
        if not self.sigma_diagonal:
            raise SystemDataError("a compiled form needs a diagonal Sigma")
        for probe in (v, -3.0 * v - 0.7):
            pairs = [(c.sigma(probe), self.Sigma(probe)), (c.c * probe, self.h2(probe))]
            pairs.append((c.c_inv * probe, self.h2_inv(probe)))
            if c.h1 is not None:
                pairs.append((c.h1 * probe, self.h1(probe)))
            if not all(np.allclose(a, b, rtol=1e-12, atol=0) for a, b in pairs):
                raise SystemDataError("the compiled form disagrees with Sigma, h1, h2 or h2_inv")

    @property
    def has_rest(self) -> bool:
        """Whether the lumped drive has a part beyond 𝒦1[z]: Θ Σ(v) 𝒦2[z] (K3) or h1(v)."""
        return self.K3 is not None or self.h1 is not None

    @property
    def nX(self) -> int:
        return self.A1.shape[-1]

    @property
    def nz(self) -> int:
        return self.Lambda.shape[-1]

    @property
    def nU(self) -> int:
        return self.G2.shape[-1]

    @property
    def batch(self) -> int | None:
        """Leading batch size if the system is batched, else None."""
        return self.Lambda.shape[0] if self.Lambda.ndim == 2 else None

    def v(self, X: Array, U: Array) -> Array:
        """Rigid relative velocity (eq:relVel)."""
        return mv(self.A2, X) + mv(self.G2, U)

    def source(self, theta: Array, v: Array, S: Array | None = None) -> Array:
        """Θ Σ(v): diagonal (..., nz) or matrix (..., nz, nz); S is Σ(v) if known."""
        S = self.Sigma(v) if S is None else S
        return theta * S if self.sigma_diagonal else theta[..., :, None] * S

    def apply_source(self, theta_sigma: Array, x: Array) -> Array:
        return theta_sigma * x if self.sigma_diagonal else mv(theta_sigma, x)

    def Y1_rate(self, v: Array, v_rate: Array) -> Array:
        """dY1/dt = h2'(v) dv/dt (chain rule, exact)."""
        if self.dh2 is None:
            return v_rate
        d = self.dh2(v)
        return d * v_rate if d.shape == v.shape else mv(d, v_rate)

    def phi(self, v: Array, Y1: Array, S: Array | None = None) -> Array:
        """The raw regressor φ = −Λ Σ(v) Λ⁻¹ Y1 with v = h2⁻¹(Y1) (tex label eq:sssss3); Y2 = −Θ φ + dY1/dt
        (eq:Y2, Θ and Λ commute). S is Σ(v) if known."""
        S = self.Sigma(v) if S is None else S
        if self.sigma_diagonal:
            return -S * Y1
        return -mv(self.Lambda[..., :, None] * S / self.Lambda[..., None, :], Y1)


def planar_pose(body: Array) -> Callable[[Array, Array], Array]:
    """The display pose (ψ, x, y) of a body in the plane whose body-frame velocities,
    forward u, lateral w and yaw rate ω, are affine in X: (u, w, ω) = body · (1, X), with
    ``body`` (3, 1 + nX) or (B, 3, 1 + nX). Its rate, as ``System.pose`` takes it:
    dψ/dt = ω, dx/dt = u cos ψ − w sin ψ, dy/dt = u sin ψ + w cos ψ."""
    body = np.asarray(body, dtype=float)

    def rate(X: Array, P: Array) -> Array:
        u, w, om = np.moveaxis(mv(body, np.concatenate([np.ones(X.shape[:-1] + (1,)), X], -1)), -1, 0)
        c0, c1 = np.cos(P[..., 0]), np.cos(P[..., 0] - np.pi / 2)  # cos ψ, sin ψ
        return np.stack([om, u * c0 - w * c1, u * c1 + w * c0], -1)

    return rate


def observer_gain_from_q(system: System, q: float) -> Array:
    """L1 = −(A1 + q I) A2⁻¹, so that A1 + L1 A2 = −q I (needs A2 square, invertible)."""
    if system.nX != system.nz:
        raise SystemDataError("L1 from q needs a square A2 (nX == nz); give L1 instead")
    A2 = system.A2
    if np.any(np.abs(np.linalg.det(A2)) < 1e-12 * np.max(np.abs(A2)) ** system.nX):
        raise SystemDataError("L1 from q needs an invertible A2; give L1 instead")
    eye = np.eye(system.nX)
    return -(system.A1 + q * eye) @ np.linalg.inv(A2)


def check_hurwitz(system: System, L1: Array) -> None:
    """Reject an L1 for which A1 + L1 A2 is not Hurwitz (eq:observer needs it)."""
    eig = np.linalg.eigvals(system.A1 + L1 @ system.A2)
    worst = float(np.max(eig.real))
    if not np.isfinite(worst) or worst >= 0.0:
        raise SystemDataError(f"A1 + L1 A2 is not Hurwitz (largest real part of an eigenvalue {worst:.3g})")
