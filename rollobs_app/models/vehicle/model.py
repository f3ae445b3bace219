"""The paper's example (Section 4): single-track lateral dynamics with distributed
Dahl friction in both contact patches, as an instance of ``System`` (eq:MatricesOOO).

    v1 = v_y + l1 r − v_x δ1,   v2 = v_y − l2 r − v_x δ2                 (eq:slipAngles)
    F_yi = L_i ∫₀¹ p_i(ξ) σ_i z_i(ξ) dξ,   p_i(ξ) = p0_i exp(−a_i ξ)      (eq:Fi, eq:PressureDistr)
    dv_y/dt = −(F_y1 + F_y2)/m − v_x r,   dr/dt = −(l1 F_y1 − l2 F_y2)/I_z (eq:rigid)
    ∂z_i/∂t + (v_x/L_i) ∂z_i/∂ξ = −θ_i σ_i |v_i| / μ_i(v_i) · z_i + 2 v_i   (Eq:PDEz)

θ_i scales the friction the other way round from grip: the saturated deflection is
2 μ_i/(θ_i σ_i), so grip goes as μ_i/θ_i and a larger θ is a more slippery road.
"""

from __future__ import annotations

import dataclasses
from typing import Literal

import numpy as np

from ...core.signals import Steering
from ...core.system import CompiledForm, System, planar_pose
from ...core.validate import at_most, nonnegative, positive
from ..base import FRONT, HAT, HAT_REAR, REAR, Controls, FrictionTable, InputsTable, Model, Patch, stack
from .columns import COLUMNS
from .scene import SCENE

Array = np.ndarray
Pair = tuple[float, float]
Steps = tuple[tuple[float, float], ...]


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class Mu:
    """Nominal friction coefficient μ_i(v) per axle: constant, or Stribeck
    μ(v) = μ_c + (μ_s − μ_c) exp(−|v / v_s|)."""

    kind: Literal["constant", "stribeck"] = "constant"
    value: Pair = (1.0, 1.0)  # constant μ_i [-]
    mu_c: Pair = (0.8, 0.8)  # Coulomb level [-] (stribeck)
    mu_s: Pair = (1.0, 1.0)  # static level [-] (stribeck)
    v_s: Pair = (3.5, 3.5)  # Stribeck velocity [m/s] (stribeck)

    def __post_init__(self) -> None:
        positive(self, "value", "mu_c", "mu_s", "v_s")
        for name in ("value", "mu_c", "mu_s"):
            at_most(self, name, 100.0)

    def __call__(self, v: Array) -> Array:
        if self.kind == "constant":
            return np.asarray(self.value)
        mu_c, mu_s = np.asarray(self.mu_c), np.asarray(self.mu_s)
        return mu_c + (mu_s - mu_c) * np.exp(-np.abs(v / np.asarray(self.v_s)))


LIMITS = dict(vx=200.0, m=1e6, Iz=1e7, l=50.0, L=5.0, sigma=1e5, p0=1e8, a=50.0)


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class Vehicle:
    """Single-track parameters (docs/model.md, "The vehicle"; the paper's values are the defaults)."""

    vx: float = 20.0  # longitudinal speed [m/s]
    m: float = 1300.0  # mass [kg]
    Iz: float = 2000.0  # yaw inertia [kg m²]
    l: Pair = (1.0, 1.6)  # CoG to front, rear axle [m]
    L: Pair = (0.11, 0.09)  # contact patch lengths [m]
    sigma: Pair = (165.0, 415.0)  # normalised micro-stiffness [1/m]
    p0: Pair = (3.75e4, 2.86e4)  # pressure at the leading edge [N/m]
    a: Pair = (0.1, 0.1)  # pressure decay rate [-]
    mu: Mu = Mu()

    def __post_init__(self) -> None:
        positive(self, "vx", "m", "Iz", "l", "L", "sigma", "p0")
        nonnegative(self, "a")
        for name, limit in LIMITS.items():  # beyond these the numbers are no vehicle
            at_most(self, name, limit)

    @property
    def Lambda(self) -> Array:
        return self.vx / np.asarray(self.L)


def _stack(vehicles: list[Vehicle], name: str) -> Array:
    return stack(vehicles, name, 2)


def vehicle_system(vehicles: Vehicle | list[Vehicle]) -> System:
    """The vehicle as a ``System``; a list gives a batched system (leading axis B)."""
    batched = isinstance(vehicles, list)
    vs = vehicles if batched else [vehicles]
    vx = _stack(vs, "vx")[:, :1]  # (B, 1)
    m, Iz = _stack(vs, "m")[:, 0], _stack(vs, "Iz")[:, 0]
    l, L, sigma, p0, a = (_stack(vs, n) for n in ("l", "L", "sigma", "p0", "a"))
    B = len(vs)
    zero = np.zeros(B)
    A1 = np.stack([np.stack([zero, -vx[:, 0]], -1), np.stack([zero, zero], -1)], -2)
    A2 = np.stack([np.stack([np.ones(B), l[:, 0]], -1), np.stack([np.ones(B), -l[:, 1]], -1)], -2)
    G1 = -np.stack([np.stack([1 / m, 1 / m], -1), np.stack([l[:, 0] / Iz, -l[:, 1] / Iz], -1)], -2)
    G2 = -vx[:, :, None] * np.eye(2)
    frictions = [v.mu for v in vs]
    same_mu = all(f == frictions[0] for f in frictions)

    def squeeze(x: Array) -> Array:
        return x if batched else x[0]

    sig, c, dec = squeeze(sigma), squeeze(L * sigma * p0), squeeze(a)

    def mu(v: Array) -> Array:
        if same_mu:
            return frictions[0](v)
        return np.stack([f(v[b]) * np.ones(2) for b, f in enumerate(frictions)])

    if same_mu and frictions[0].kind == "constant":
        sig_mu = -sig / np.asarray(frictions[0].value)

        def Sigma(v: Array) -> Array:
            return sig_mu * np.abs(v)
    else:

        def Sigma(v: Array) -> Array:
            return -sig * np.abs(v) / mu(v)

    def K1(xi: Array) -> Array:
        # ξ (n,) or (B, n) → diag(L σ p0 exp(−a ξ)), (..., n, 2, 2)
        d = c[..., None, :] * np.exp(-dec[..., None, :] * xi[..., None])
        return d[..., :, None] * np.eye(2)

    # the planar pose for display (docs/model.md, "The vehicle"): forward speed v_x,
    # lateral speed v_y = X[0], yaw rate r = X[1]
    body = np.zeros((B, 3, 3))
    body[:, 0, 0], body[:, 1, 1], body[:, 2, 2] = vx[:, 0], 1.0, 1.0
    body = squeeze(body)

    lam = vx / L
    stribeck = [f.kind == "stribeck" for f in frictions]
    mu_c = np.array([f.mu_c if st else f.value for f, st in zip(frictions, stribeck)], dtype=float)
    mu_s = np.array([f.mu_s if st else f.value for f, st in zip(frictions, stribeck)], dtype=float)
    v_s = np.array([f.v_s if st else (1.0, 1.0) for f, st in zip(frictions, stribeck)], dtype=float)
    compiled = CompiledForm(
        s=squeeze(sigma),
        mu_c=squeeze(mu_c),
        mu_s=squeeze(mu_s),
        v_s=squeeze(v_s),
        c=2.0,
        c_inv=0.5,
        pose=body,
    )
    return System(
        A1=squeeze(A1),
        A2=squeeze(A2),
        G1=squeeze(G1),
        G2=squeeze(G2),
        Lambda=squeeze(lam),
        Sigma=Sigma,
        K1=K1,
        h2=lambda v: 2.0 * v,
        h2_inv=lambda y: 0.5 * y,
        dh2=lambda v: np.full_like(v, 2.0),
        pose=planar_pose(body),
        names={c.name: (c.key, c.index) for c in COLUMNS if c.export},
        compiled=compiled,
    )


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class Friction(FrictionTable):
    """θ_i per axle. A larger θ is a more slippery road: grip goes as μ/θ."""

    theta_1: Steps = ((0.0, 1.2), (5.0, 0.6))
    theta_2: Steps = ((0.0, 0.8), (5.0, 0.4))


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class SteeringPair(InputsTable):
    """The steering angle δ_i(t) of each axle (``core.signals.Steering``)."""

    front: Steering = Steering(amplitude=(0.05, 0.01), omega=(2.0, 4.0))
    rear: Steering = Steering()


MODEL = Model(
    name="single_track",
    title="single-track vehicle, distributed Dahl friction in both tyres (the paper's example)",
    section="vehicle",
    params=Vehicle,
    friction=Friction,
    inputs=SteeringPair,
    system=vehicle_system,
    columns=COLUMNS,
    patches=(
        Patch("front", "₁", FRONT, HAT, z_scale=2.0, y_tick=10.0),
        Patch("rear", "₂", REAR, HAT_REAR, z_scale=4.0, y_tick=5.0),
    ),
    patch_lengths=lambda v: tuple(v.L),
    views={"states": "v_y [m/s] blue, r [rad/s] red", "inputs": "steering δ [rad]", "forces": "tyre forces [N]"},
    scene=SCENE,
    controls=Controls(
        input_folder="Steering (front)",
        input_unit="rad",
        amplitude=(0.0, 0.15, 0.005),
        offset=(-0.1, 0.1, 0.002),
        offset_label="Manual δ [rad]",
        offset_hint="A constant front steering angle added to the signal",
        speed_ratio="Speed mismatch v̂x/vx",
        unexcited="the steering no longer excites the tyres",
        model_error=("sigma", "mu.value", "m", "Iz", "L"),
    ),
)
