"""Discretisations of the transport PDE  ∂z/∂t + Λ ∂z/∂ξ = a(t) z + b(t),  z(0, t) = 0.

``a = Θ Σ(v)`` and ``b = h2(v)`` do not depend on ξ (docs/model.md §9), so along each
characteristic the PDE is the scalar linear ODE dz/dt = a z + b. Both schemes store
the profile of every component on a grid of their own and offer the same
operations: advance one step, the linear functionals ∫ K(ξ) z dξ (+ K2 z(1)), the
L² quadratic forms of the norms, and interpolation to output points.

Arrays carry a leading batch axis B: a profile is ``(B, nz, n)`` with n the number
of stored values per component (flattened), coefficients are ``(B, nz)``.

* ``Characteristics`` (order 2): a Lagrangian grid that moves with the
  characteristics, m segments of width λ Δt / m entering per step, so transport is
  exact and the initial jump stays sharp between two segments. Each segment keeps
  its two end values, so a discontinuity costs nothing. The source is integrated
  exactly for coefficients linear in time over the step (exponential integrator;
  with a, b from a second-order predictor the step is second order). Functionals
  use the trapezoidal rule on the segments (second order in Δt). It needs a
  diagonal Θ Σ(v); a coupled Σ uses ``Upwind``.
* ``Upwind`` (order 1): the paper's first-order upwind differences on the nodes
  ξ_k = k Δξ with explicit Euler in time; CFL λ Δt / Δξ ≤ 1. Any Σ.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from . import records as rec

Array = np.ndarray


def exprel(x: Array) -> Array:
    """(eˣ − 1)/x, 1 at x = 0 (scipy.special.exprel without importing scipy.special,
    which costs a quarter of a second at start-up)."""
    x = np.where(x == 0.0, 1e-300, x)  # expm1(1e-300)/1e-300 == 1.0 exactly
    return np.expm1(x) / x


def _kernel_at(K: Callable[[Array], Array], xi: Array, batched: bool) -> Array:
    """K(ξ) at positions xi (B, nz, n) → (B, nz_out, nz, n); column j at component j's points."""
    B, nz, n = xi.shape
    if batched:
        k = np.asarray(K(xi.reshape(B, nz * n)), dtype=float)  # (B, nz*n, nz, nz)
    else:
        k = np.asarray(K(xi.reshape(-1)), dtype=float).reshape(B, nz * n, nz, nz)
    k = k.reshape(B, nz, n, nz, nz)  # [b, j(component of xi), k, i, j']
    cols = k[:, np.arange(nz), :, :, np.arange(nz)]  # (nz_j, B, n, nz_i): K[i, j] at comp j points
    return np.transpose(cols, (1, 3, 0, 2))  # (B, nz_i, nz_j, n)


class Interp:
    """Sparse linear interpolation: each target point reads two stored values."""

    def __init__(self, idx: Array, w: Array) -> None:
        self.idx, self.w = idx, w  # (B, nz, nx, 2) flat indices and weights

    def __call__(self, z: Array) -> Array:
        """Values at the target points for profiles z (..., B, nz, n): (..., B, nz, nx)."""
        B, nz, nx, _ = self.idx.shape
        idx = np.broadcast_to(self.idx.reshape(B, nz, 2 * nx), z.shape[:-1] + (2 * nx,))
        return (np.take_along_axis(z, idx, axis=-1).reshape(z.shape[:-1] + (nx, 2)) * self.w).sum(-1)

    def dense(self, n: int) -> Array:
        """The same map as a dense (B, nz, nx, n) array."""
        B, nz, nx, _ = self.idx.shape
        D = np.zeros((B, nz, nx, n))
        b, j, p = np.meshgrid(np.arange(B), np.arange(nz), np.arange(nx), indexing="ij")
        for e in range(2):
            np.add.at(D, (b, j, p, self.idx[..., e]), self.w[..., e])
        return D


class _Grid:
    """What both schemes share: functionals, quadratic forms and interpolation from
    a piecewise-linear representation of each component's profile."""

    order: int
    points: Array  # (B, nz, n) position of each stored value
    sides: Array  # (n,) −1: value is a right limit at its point (segment start), +1: left limit, 0: node

    def _setup(self, K1, K2, K3, batched: bool, xi_out: Array, alpha: float) -> None:
        B, nz, n = self.points.shape
        qw = self.quad_weights()  # (B, nz, n): ∫ f z dξ ≈ Σ_k qw_k f(p_k) z_k for smooth f
        at_one = self.locate(np.ones((B, nz, 1)), +1).dense(n)[:, :, 0, :]  # z(1) = Σ at_one · z

        def functional(K, K_end) -> Array | None:
            if K is None and K_end is None:
                return None
            W = np.zeros((B, nz, nz, n))  # [b, i, j, k]: output i from component j
            if K is not None:
                W += _kernel_at(K, self.points, batched) * qw[:, None, :, :]
            if K_end is not None:
                W += np.asarray(K_end)[..., :, :, None] * at_one[:, None, :, :]
            return W.reshape(B, nz, nz * n)

        self.W1 = functional(K1, K2)
        self.W3 = functional(K3, None)
        self.to_out = self.locate(np.broadcast_to(xi_out, (B, nz, xi_out.size)), -1)
        self.G_plain = self.gram(0.0)
        self.G_lyap = self.gram(alpha)

    # --- linear functionals -------------------------------------------------------
    def functional(self, W: Array | None, z: Array) -> Array:
        """(B, nz) values of the functional with weights W for profiles z (B, nz, n)."""
        if W is None:
            return np.zeros(z.shape[:2])
        return (W @ z.reshape(z.shape[0], -1, 1))[..., 0]

    def contributions(self, W: Array, z: Array) -> Array:
        """C[b, i, j]: the part of the functional's output i from component j, (B, nz, nz)."""
        B, nz, n = z.shape
        return np.einsum("bijn,bjn->bij", W.reshape(B, nz, nz, n), z)

    def _record(self, B: int, m: int, tau: Array, frac: Array, lam: Array) -> rec.Grid:
        """``records.Grid`` of B members with this grid's 𝒦1 and 𝒦2 weights by block
        (B, nz, nz, n; 𝒦2's zeros where there is no K3), and which blocks are not zero."""
        nz = self.points.shape[1]
        W = rec.floats(self.W1.reshape(B, nz, nz, -1))
        W3 = np.zeros(W.shape) if self.W3 is None else rec.floats(self.W3.reshape(W.shape))
        return rec.Grid(
            order=int(self.order),
            m=int(m),
            tau=rec.floats(tau),
            frac=rec.floats(frac),
            lam=rec.floats(lam),
            W1=W,
            mask=np.abs(W).sum(-1) > 0,
            W3=W3,
            mask3=np.abs(W3).sum(-1) > 0,
        )

    def profile(self, z: Array) -> Array:
        """z on the output grid: (..., B, nz, n_out)."""
        return self.to_out(z)

    def onto(self, other: _Grid) -> Interp | None:
        """Interpolation from other's stored values to self's points (None: same grid)."""
        if type(self) is type(other) and np.array_equal(self.points, other.points):
            return None
        return other.locate(self.points, self.sides)


class Characteristics(_Grid):
    """Exact transport on a grid moving with the characteristics (order 2 overall)."""

    order = 2

    def __init__(
        self,
        Lambda: Array,
        dt: float,
        m: int,
        *,
        K1,
        K2=None,
        K3=None,
        batched=False,
        xi_out: Array,
        alpha: float = 1.0,
    ) -> None:
        Lambda = np.atleast_2d(np.asarray(Lambda, dtype=float))  # (B, nz)
        self.dt, self.m = float(dt), int(m)
        self.delta = Lambda * self.dt / self.m  # (B, nz) segment width in ξ
        self.nseg = np.ceil(1.0 / self.delta - 1e-9).astype(int)  # segments that touch [0, 1)
        self.K = max(int(self.nseg.max()), self.m) + 1
        k = np.arange(self.K)
        left = k * self.delta[..., None]  # (B, nz, K)
        self.left = left
        self.points = np.stack([left, left + self.delta[..., None]], axis=-1).reshape(*left.shape[:2], 2 * self.K)
        self.sides = np.tile([-1.0, 1.0], self.K)
        # residence times of the inflow end points, 0 .. dt
        self.tau = np.arange(self.m + 1) * (self.dt / self.m)
        self._frac = self.tau / (2.0 * self.dt)
        self._setup(K1, K2, K3, batched, xi_out, alpha)

    def record(self, B: int) -> rec.Grid:
        """The grid as the compiled engine's steps take it (``records.Grid``; no upwind rates)."""
        return self._record(B, self.m, self.tau, self._frac, np.zeros((B, self.points.shape[1])))

    def _fraction(self) -> Array:
        """Part s ∈ [0, 1] of each segment that lies in [0, 1]: (B, nz, K)."""
        return np.clip((1.0 - self.left) / self.delta[..., None], 0.0, 1.0)

    def quad_weights(self) -> Array:
        s = self._fraction()
        d = self.delta[..., None] * s
        # trapezoid on the part [l, l + sδ] of a segment inside the patch; there
        # z(l + sδ) = (1 − s) z_l + s z_r. In the one clipped segment f(l + sδ) is taken
        # as f at the stored points, an O(δ²) error.
        wl = 0.5 * d * (1.0 + (1.0 - s))
        wr = 0.5 * d * s
        return np.stack([wl, wr], axis=-1).reshape(*s.shape[:2], 2 * self.K)

    def locate(self, x: Array, side: float | Array) -> Interp:
        """Interpolation to the points x (B, nz, nx). At a shared end point, side −1
        reads the segment that starts there, +1 the one that ends there."""
        side = np.broadcast_to(np.asarray(side, dtype=float), x.shape[-1:])
        u = x / self.delta[..., None]  # position in segment units
        k = np.where(side > 0, np.ceil(u - 1e-9) - 1, np.floor(u + 1e-9))
        k = np.clip(k, 0, self.K - 1).astype(int)
        s = np.clip(u - k, 0.0, 1.0)
        return Interp(np.stack([2 * k, 2 * k + 1], axis=-1), np.stack([1.0 - s, s], axis=-1))

    def gram(self, alpha: float) -> tuple[Array, Array, Array]:
        """∫₀¹ e^{−αξ} z² dξ per segment as g00 zl² + 2 g01 zl zr + g11 zr² (exact for α = 0,
        the weight taken at the segment's mid point otherwise), each (B, nz, K)."""
        s = self._fraction()
        d = self.delta[..., None]
        w = np.exp(-alpha * (self.left + 0.5 * d * s))
        return (w * d * (1.0 - (1.0 - s) ** 3) / 3.0, w * d * (s**2 / 2.0 - s**3 / 3.0), w * d * s**3 / 3.0)

    def flat_gram(self, G: tuple[Array, Array, Array]) -> tuple[Array, Array]:
        """The Gram as weights on the stored values: Σ D_q z_q² + O_q z_q z_{q+1}, each (B, nz, 2K)."""
        g00, g01, g11 = G
        D = np.stack([g00, g11], axis=-1).reshape(*g00.shape[:2], -1)
        O = np.stack([2.0 * g01, np.zeros_like(g01)], axis=-1).reshape(D.shape)
        return D, O

    def quadratic(self, z: Array, *Gs: tuple[Array, Array, Array]) -> Array | tuple[Array, ...]:
        """Σ over components of ∫ weight z² for z (..., B, nz, 2K): (..., B), one per Gram."""
        zl, zr = z[..., 0::2], z[..., 1::2]
        prods = (zl * zl, 2.0 * zl * zr, zr * zr)
        out = tuple(sum(np.einsum("...jk,...jk->...", p, g) for p, g in zip(prods, G)) for G in Gs)
        return out[0] if len(out) == 1 else out

    def init(self, z0: Array) -> Array:
        """Profile from a constant initial value z0 (nz,) or (B, nz)."""
        z0 = np.asarray(z0, dtype=float)
        return np.broadcast_to(z0[..., None], self.points.shape).copy()

    def step(self, z: Array, a0: Array, b0: Array, a1: Array, b1: Array, k: int = 1) -> Array:
        """Advance Δt/k (k divides m) with a, b linear in time from (a0, b0) to (a1, b1),
        all (B, nz); the profile moves by m/k segments.

        A point that has been in the patch for τ ≤ Δt/k (an inflow point) saw the mean
        of a, b over [t1 − τ, t1]; every older point saw the means over the whole
        step, which are the last entries. z(t1) = exp(ā τ) z(t1 − τ) + b̄ τ exprel(ā τ).
        """
        mk = self.m // k
        tau = self.tau[: mk + 1]
        if a1 is a0 and b1 is b0:  # constant coefficients (the predictor)
            x = a0[..., None] * tau
            zin = b0[..., None] * tau * exprel(x)
        else:
            frac = self._frac[: mk + 1] * k
            x = (a1[..., None] - (a1 - a0)[..., None] * frac) * tau  # (B, nz, m/k + 1)
            zin = (b1[..., None] - (b1 - b0)[..., None] * frac) * tau * exprel(x)
        out = np.empty(z.shape)
        m2 = 2 * mk
        out[..., 0:m2:2] = zin[..., :-1]
        out[..., 1:m2:2] = zin[..., 1:]
        tail = out[..., m2:]
        np.multiply(np.exp(x[..., -1:]), z[..., : z.shape[-1] - m2], out=tail)
        tail += zin[..., -1:]
        return out


class Upwind(_Grid):
    """The paper's first-order upwind finite differences with explicit Euler (order 1)."""

    order = 1

    def __init__(
        self,
        Lambda: Array,
        dt: float,
        dxi: float,
        *,
        K1,
        K2=None,
        K3=None,
        batched=False,
        xi_out: Array,
        alpha: float = 1.0,
        sigma_diagonal: bool = True,
    ) -> None:
        Lambda = np.atleast_2d(np.asarray(Lambda, dtype=float))
        n = 1.0 / dxi
        if abs(n - round(n)) > 1e-9 * n:
            raise ValueError(f"1/dxi must be an integer, got dxi = {dxi}")
        self.N = int(round(n))
        self.dt, self.dxi = float(dt), 1.0 / self.N
        self.cfl = Lambda * self.dt / self.dxi  # (B, nz)
        self.sigma_diagonal = sigma_diagonal
        x = np.arange(self.N + 1) * self.dxi
        self.points = np.broadcast_to(x, Lambda.shape + x.shape).copy()
        self.sides = np.zeros(self.N + 1)
        self._setup(K1, K2, K3, batched, xi_out, alpha)

    def record(self, B: int) -> rec.Grid:
        """The grid as the compiled engine's steps take it (``records.Grid``: the rates λ;
        no residence times)."""
        return self._record(B, 1, np.zeros(2), np.zeros(2), self.cfl / self.dt)

    def quad_weights(self) -> Array:
        w = np.full(self.points.shape, self.dxi)
        w[..., 0] = w[..., -1] = 0.5 * self.dxi
        return w

    def locate(self, x: Array, side: float | Array) -> Interp:
        """Linear interpolation between nodes to the points x (B, nz, nx)."""
        u = np.clip(x / self.dxi, 0.0, self.N)
        k = np.clip(np.floor(u), 0, self.N - 1).astype(int)
        s = u - k
        return Interp(np.stack([k, k + 1], axis=-1), np.stack([1.0 - s, s], axis=-1))

    def gram(self, alpha: float) -> Array:
        """Trapezoidal weights of ∫₀¹ e^{−αξ} z² dξ on the nodes, (B, nz, N + 1)."""
        return self.quad_weights() * np.exp(-alpha * self.points)

    def flat_gram(self, G: Array) -> tuple[Array, Array]:
        """As ``Characteristics.flat_gram``: the trapezoidal weights, no cross terms."""
        return G, np.zeros_like(G)

    def quadratic(self, z: Array, *Gs: Array) -> Array | tuple[Array, ...]:
        zz = z * z
        out = tuple(np.einsum("...jk,...jk->...", zz, G) for G in Gs)
        return out[0] if len(out) == 1 else out

    def init(self, z0: Array) -> Array:
        z = np.broadcast_to(np.asarray(z0, dtype=float)[..., None], self.points.shape).copy()
        z[..., 0] = 0.0  # the boundary condition wins at ξ = 0
        return z

    def step(self, z: Array, a0: Array, b0: Array, a1: Array, b1: Array, k: int = 1) -> Array:
        """One explicit Euler step of Δt/k of the upwind semi-discretisation (uses a0, b0)."""
        lam = (self.cfl / self.dt)[..., None]
        src = a0[..., None] * z if self.sigma_diagonal else a0 @ z
        rate = src + b0[..., None]
        rate[..., 1:] -= lam * (z[..., 1:] - z[..., :-1])
        out = z + (self.dt / k) * rate
        out[..., 0] = 0.0
        return out
