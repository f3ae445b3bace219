"""The scalar member of the class (docs/model.md, "The scalar model"): one lumped
state x, one transport component z, one input u, Dahl-like friction,

    v = x − u,   dx/dt = a x + g (∫₀¹ k e^(−b ξ) z(ξ) dξ + k2 z(1))
    ∂z/∂t + λ ∂z/∂ξ = −θ s |v| / μ · z + c v,   z(0, t) = 0

a block sliding on a belt of speed u, say, held by a brush whose bristles enter at
ξ = 0. Measured at the entrance: Y1 = c v and Y2 (docs/model.md §2). No pose.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ...core.signals import Steering
from ...core.system import CompiledForm, System
from ...core.validate import at_most, positive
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

Array = np.ndarray
Steps = tuple[tuple[float, float], ...]


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class Plant:
    """``[plant]``: the scalar model's parameters."""

    a: float = -1.0  # dx/dt's own rate [1/s] (A1)
    g: float = -0.01  # the force's gain on x (G1)
    k: float = 80.0  # K1(ξ) = k e^(−b ξ)
    b: float = 1.0  # its decay over the patch [-]
    k2: float = 0.0  # K2: the weight of the trailing edge's z(1) in the force
    lam: float = 100.0  # transport speed λ [1/s]
    s: float = 50.0  # friction stiffness: Σ(v) = −s |v| / μ
    mu: float = 1.0  # friction level μ [-]
    c: float = 2.0  # h2(v) = c v

    def __post_init__(self) -> None:
        positive(self, "k", "lam", "s", "mu", "c")
        for name in ("a", "g", "k", "b", "k2", "lam", "s", "mu", "c"):
            at_most(self, name, 1e6)


def scalar_system(plants: list[Plant]) -> System:
    """The scalar model as a ``System`` with a leading batch axis over ``plants``."""
    col = {n: stack(plants, n, 1) for n in ("a", "g", "k", "b", "k2", "lam", "s", "mu", "c")}  # each (B, 1)
    B = len(plants)
    k, b, s_mu, c, one = col["k"], col["b"], col["s"] / col["mu"], col["c"], np.ones((B, 1))
    if np.any(c != c[0]):
        raise ValueError("plant.c must be the same for every run of a batch")
    c0 = float(c[0, 0])

    def K1(xi: Array) -> Array:  # ξ (n,) or (B, n) → (B, n, 1, 1)
        return (k[..., None, :] * np.exp(-b[..., None, :] * xi[..., None]))[..., None]

    return System(
        A1=col["a"][:, :, None],
        A2=np.ones((B, 1, 1)),
        G1=col["g"][:, :, None],
        G2=-np.ones((B, 1, 1)),
        Lambda=col["lam"],
        Sigma=lambda v: -s_mu * np.abs(v),
        K1=K1,
        K2=col["k2"][:, :, None],
        h2=lambda v: c0 * v,
        h2_inv=lambda y: y / c0,
        dh2=lambda v: np.full_like(v, c0),
        names={c.name: (c.key, c.index) for c in COLUMNS if c.export},
        compiled=CompiledForm(s=s_mu, mu_c=one, mu_s=one, v_s=one, c=c0, c_inv=1 / c0),  # μ constant: μc = μs
    )


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class Friction(FrictionTable):
    theta_1: Steps = ((0.0, 1.5), (4.0, 0.8))


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class Inputs(InputsTable):
    """The belt's speed u(t)."""

    u: Steering = Steering(amplitude=(0.3,), omega=(3.0,))


C = Column
COLUMNS = (
    C("x", "X", 0, "x true", "", "states/x", FRONT, width=THIN),
    C("x_hat", "X_hat", 0, "x estimate", "", "states/x", FRONT),
    C("u", "U", 0, "u", "", "steering", FRONT),
    C("du", "U_rate", 0, "du/dt", "1/s", ""),
    C("theta_1", "theta", 0, "θ true", "", "theta/contact", FRONT, width=THIN),
    C("theta_hat_1", "theta_hat", 0, "θ estimate", "", "theta/contact", FRONT),
    C("F", "K1z", 0, "F true", "", "forces/contact", FRONT, width=THIN),
    C("F_hat", "K1z_hat", 0, "F estimate", "", "forces/contact", FRONT),
    C("Y1_1", "Y1", 0, "Y1", "", "measurements/Y1", FRONT),
    C("Y2_1", "Y2", 0, "Y2", "1/s", "measurements/Y2", FRONT),
    C("Y1_hat_1", "Y1_hat", 0, "Y1 predicted", "", "measurements/Y1/predicted", HAT),
    C("Y2_hat_1", "Y2_hat", 0, "Y2 predicted", "1/s", "measurements/Y2/predicted", HAT),
    *NORMS_AND_PE,
    C("phi_f_1", "phi_f", 0, "phi_f", "", "estimator/phi_f", DARK, export=False),
)
del C

MODEL = Model(
    name="scalar",
    title="a scalar plant with one Dahl contact (one state, one patch, one input)",
    section="plant",
    params=Plant,
    friction=Friction,
    inputs=Inputs,
    system=scalar_system,
    columns=COLUMNS,
    patches=(Patch("contact", "", FRONT, HAT, z_scale=1.0, y_tick=10.0),),
    patch_lengths=lambda p: (0.1,),
    views={"states": "x blue", "inputs": "belt speed u", "forces": "friction force F"},
    controls=Controls(
        input_folder="Belt speed u",
        offset_label="u offset",
        unexcited="the belt no longer excites the contact",
        model_error=("s", "mu", "k"),
    ),
    defaults={
        "initial": {"X": [0.8], "z": [0.05], "X_hat": [0.0], "z_hat": [0.0], "theta_hat": [0.0]},
        "observer": {"q": 30.0, "rho": 20.0, "psi": 20.0, "Gamma": [2000.0]},
        "sensors": {"noise_Y1": [0.0], "noise_Y2": [0.0]},
        "lyapunov": {"P": [1.0]},
    },
)
