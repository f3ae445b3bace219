"""The longitudinal LuGre quarter car (docs/model.md, "5c. The LuGre quarter car"): one
wheel's contact patch with distributed LuGre friction, at a nominal speed V0.

    v = U − V,   U = ωR (the wheel's circumferential speed), V the car's speed
    ∂z/∂t + λ ∂z/∂ξ = θ Σ(v) z + v,   z(0, t) = 0,   λ = V0/L
    Σ(v) = −σ0 |v| / g(v),   g(v) = μc + (μs − μc) exp(−|v/vs|^α)        (Stribeck)
    F = Fn ∫₀¹ (σ0 z + σ1 ∂z/∂t) f(ξ) dξ + Fn σ2 v,   m dV/dt = −c V + F

with f the normalised pressure distribution (∫f = 1). Putting the PDE in for ∂z/∂t and
integrating by parts (z(0) = 0) gives the class's terms:

    K1(ξ) = Fn (σ0 f(ξ) + σ1 λ f′(ξ)),   K2 = −Fn σ1 λ f(1),   K3(ξ) = Fn σ1 f(ξ)
    h1(v) = Fn (σ1 ∫f + σ2) v,   h2(v) = v
    A1 = −c/m,   G1 = 1/m,   A2 = −1,   G2 = 1

The transport speed is held at V0: a λ that follows V is outside the class. θ scales
the bristles' relaxation as in Canudas-de-Wit et al. (2003): θ = 1 is the dry road the
parameters were fitted to, a larger θ less grip (the saturated force goes as g/θ).
Its ``CompiledForm`` (Σ with the Stribeck exponent α, h1 linear; K3 through the grid's
weights) runs it on the compiled engine too.
"""

from __future__ import annotations

import dataclasses
from typing import Literal

import numpy as np

from ...core.signals import Steering
from ...core.system import CompiledForm, System
from ...core.validate import at_most, nonnegative, positive
from ..base import (
    DARK,
    FRONT,
    HAT,
    NORMS_AND_PE,
    THIN,
    Column,
    Controls,
    FrictionTable,
    InputsTable,
    Model,
    Patch,
    stack,
)
from .scene import SCENE

Array = np.ndarray
Steps = tuple[tuple[float, float], ...]

FIELDS = ("V0", "m", "c", "Fn", "L", "sigma0", "sigma1", "sigma2", "mu_c", "mu_s", "v_s", "alpha", "decay")
LIMITS = dict(V0=200.0, m=1e5, c=1e5, Fn=1e6, L=5.0, sigma0=1e5, sigma1=1e3, sigma2=10.0, mu_c=10.0, mu_s=10.0)


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class Wheel:
    """``[wheel]``: the quarter car and its tyre (docs/model.md §5c has the sources).

    The LuGre parameters are those of Canudas-de-Wit et al. (2003), Table 1, as it is
    commonly quoted; m, c and Fn are assumed (a quarter of a 1600 kg car)."""

    V0: float = 20.0  # nominal speed [m/s]: the transport speed is λ = V0/L
    m: float = 400.0  # the quarter car's mass [kg]
    c: float = 4.0  # linear resistance (air, rolling) [N s/m]
    Fn: float = 3924.0  # normal load [N] (m g)
    L: float = 0.25  # contact patch length [m]
    sigma0: float = 40.0  # bristle stiffness σ0 [1/m]
    sigma1: float = 4.9487  # bristle damping σ1 [s/m]
    sigma2: float = 0.0018  # viscous friction σ2 [s/m]
    mu_c: float = 0.5  # Coulomb level μc [-]
    mu_s: float = 0.9  # static level μs [-]
    v_s: float = 12.5  # Stribeck velocity vs [m/s]
    alpha: float = 0.5  # Stribeck exponent α [-]
    pressure: Literal["uniform", "exponential"] = "uniform"  # f(ξ) = 1, or a e^(−aξ)/(1 − e^(−a))
    decay: float = 1.0  # a, the exponential distribution's decay over the patch [-]

    def __post_init__(self) -> None:
        positive(self, "V0", "m", "Fn", "L", "sigma0", "mu_c", "mu_s", "v_s", "alpha")
        nonnegative(self, "c", "sigma1", "sigma2", "decay")
        for name, limit in LIMITS.items():
            at_most(self, name, limit)
        at_most(self, "alpha", 4.0)
        at_most(self, "decay", 50.0)

    @property
    def a(self) -> float:
        """The decay of f actually used: 0 for the uniform distribution."""
        return self.decay if self.pressure == "exponential" else 0.0


def pressure(a: Array, xi: Array) -> tuple[Array, Array]:
    """f(ξ) = a e^(−aξ)/(1 − e^(−a)) and f′(ξ) = −a f(ξ), normalised (∫₀¹ f = 1); a = 0 is
    the uniform f = 1. ``a`` and ``xi`` broadcast."""
    safe = np.where(a > 0, a, 1.0)
    norm = np.where(a > 0, safe / -np.expm1(-safe), 1.0)
    f = norm * np.exp(-a * xi)
    return f, -a * f


def stribeck(p: dict[str, Array], v: Array) -> Array:
    """g(v) = μc + (μs − μc) exp(−|v/vs|^α)."""
    return p["mu_c"] + (p["mu_s"] - p["mu_c"]) * np.exp(-(np.abs(v / p["v_s"]) ** p["alpha"]))


def params(wheels: list[Wheel]) -> dict[str, Array]:
    """Every field (and a) of every member as (B, 1) floats."""
    p = {n: stack(wheels, n, 1) for n in FIELDS}
    p["a"] = np.array([[w.a] for w in wheels])
    p["lam"] = p["V0"] / p["L"]
    return p


def lugre_system(wheels: list[Wheel]) -> System:
    """The LuGre quarter car as a ``System`` with a leading batch axis over ``wheels``."""
    p = params(wheels)
    B = len(wheels)
    Fn, s0, s1, s2, lam, a = p["Fn"], p["sigma0"], p["sigma1"], p["sigma2"], p["lam"], p["a"]
    f1, _ = pressure(a, 1.0)
    int_f = np.ones((B, 1))  # f is normalised

    Fn3, s0_3, s1_3, lam3, a3 = (x[:, None, :] for x in (Fn, s0, s1, lam, a))  # (B, 1, 1)

    def K1(xi: Array) -> Array:  # ξ (n,) or (B, n) → (B, n, 1, 1)
        f, df = pressure(a3, xi[..., None])
        return (Fn3 * (s0_3 * f + s1_3 * lam3 * df))[..., None]

    def K3(xi: Array) -> Array:
        f, _ = pressure(a3, xi[..., None])
        return (Fn3 * s1_3 * f)[..., None]

    def Sigma(v: Array) -> Array:
        return -s0 * np.abs(v) / stribeck(p, v)

    h1 = Fn * (s1 * int_f + s2)  # h1(v) = h1 v
    form = CompiledForm(s=s0, mu_c=p["mu_c"], mu_s=p["mu_s"], v_s=p["v_s"], alpha=p["alpha"], c=1.0, c_inv=1.0, h1=h1)

    return System(
        A1=(-p["c"] / p["m"])[:, :, None],
        A2=-np.ones((B, 1, 1)),
        G1=(1.0 / p["m"])[:, :, None],
        G2=np.ones((B, 1, 1)),
        Lambda=lam,
        Sigma=Sigma,
        K1=K1,
        K2=(-Fn * s1 * lam * f1)[:, :, None],
        K3=K3,
        h1=lambda v: h1 * v,
        names={c.name: (c.key, c.index) for c in COLUMNS if c.export},
        compiled=form,
    )


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class Friction(FrictionTable):
    """θ of the one patch: 1 is the dry road of the parameters, a larger θ less grip."""

    theta_1: Steps = ((0.0, 1.0),)


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class Inputs(InputsTable):
    """U = ωR, the wheel's circumferential speed [m/s], with its exact rate."""

    wheel: Steering = Steering(offset=20.0, amplitude=(0.5,), omega=(6.0,))


C = Column
COLUMNS = (
    C("V", "X", 0, "V true", "m/s", "states/V", FRONT, width=THIN),
    C("V_hat", "X_hat", 0, "V estimate", "m/s", "states/V", FRONT),
    C("U", "U", 0, "U = ωR", "m/s", "steering", FRONT),
    C("dU", "U_rate", 0, "dU/dt", "m/s²", ""),
    C("theta_1", "theta", 0, "θ true", "", "theta/contact", FRONT, width=THIN),
    C("theta_hat_1", "theta_hat", 0, "θ estimate", "", "theta/contact", FRONT),
    C("F", "K1z", 0, "F true", "N", "forces/contact", FRONT, width=THIN),
    C("F_hat", "K1z_hat", 0, "F estimate", "N", "forces/contact", FRONT),
    C("Y1", "Y1", 0, "Y1 = slip velocity v", "m/s", "measurements/Y1", FRONT),
    C("Y2", "Y2", 0, "Y2", "m/s²", "measurements/Y2", FRONT),
    C("Y1_hat", "Y1_hat", 0, "Y1 predicted", "m/s", "measurements/Y1/predicted", HAT),
    C("Y2_hat", "Y2_hat", 0, "Y2 predicted", "m/s²", "measurements/Y2/predicted", HAT),
    *NORMS_AND_PE,
    C("phi_f_1", "phi_f", 0, "phi_f", "", "estimator/phi_f", DARK, export=False),
)
del C

MODEL = Model(
    name="lugre",
    title="a longitudinal quarter car, distributed LuGre friction in its one contact patch (one state, one input)",
    section="wheel",
    params=Wheel,
    friction=Friction,
    inputs=Inputs,
    system=lugre_system,
    columns=COLUMNS,
    patches=(Patch("contact", "", FRONT, HAT, z_scale=5.0, y_tick=10.0),),
    patch_lengths=lambda w: (w.L,),
    views={"states": "V [m/s]", "inputs": "U = ωR [m/s]", "forces": "friction force F [N]"},
    scene=SCENE,
    controls=Controls(
        input_folder="Wheel speed U = ωR",
        input_unit="m/s",
        amplitude=(0.0, 2.0, 0.05),
        offset=(0.0, 40.0, 0.1),
        offset_label="U offset [m/s]",
        offset_hint="The wheel's circumferential speed the sines ride on (the car's is V ≈ 20 m/s)",
        speed_ratio="Speed mismatch V̂0/V0",
        unexcited="the slip no longer excites the tyre",
        model_error=("sigma0", "mu_s", "mu_c", "sigma1", "sigma2", "Fn"),
    ),
    defaults={
        "initial": {"X": [20.0], "z": [0.0], "X_hat": [18.0], "z_hat": [0.0], "theta_hat": [0.0]},
        "observer": {"q": 30.0, "rho": 20.0, "psi": 20.0, "Gamma": [2000.0]},
        "sensors": {"noise_Y1": [0.0], "noise_Y2": [0.0]},
        "lyapunov": {"P": [1.0]},
    },
)
