"""A model of the paper's class in a file of its own (docs/models.md): a block on a
spring, dragged by a belt through a brush of distributed Dahl friction.

    x, w: the block's position [m] and velocity [m/s]; u(t): the belt's speed [m/s]
    v = w − u                                          the slip velocity (A2, G2)
    dx/dt = w,   m dw/dt = −k x − c w + F              (A1, G1)
    F = −Fn σ0 ∫₀¹ z(ξ) dξ                             (K1: the bristles pull back)
    ∂z/∂t + λ ∂z/∂ξ = θ Σ(v) z + v,   z(0, t) = 0,   Σ(v) = −σ0 |v| / μ

θ scales the bristles' relaxation (θ = 1 the dry belt, larger θ less grip). Measured:
Y1 = v (h2 the identity) and Y2. Run it with

    rollobs run --model examples/my_model.py examples/my_model.toml

It imports only numpy and rollobs_app's seam, so it runs anywhere rollobs does
(a Dask worker gets this text with its task).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from rollobs_app.core.signals import Steering
from rollobs_app.core.system import System
from rollobs_app.core.validate import at_most, nonnegative, positive
from rollobs_app.models.base import (
    DARK,
    FRONT,
    HAT,
    NORMS_AND_PE,
    REAR,
    THIN,
    Column,
    FrictionTable,
    InputsTable,
    Model,
    Patch,
    stack,
)

Steps = tuple[tuple[float, float], ...]
FIELDS = ("m", "k", "c", "Fn", "sigma0", "mu", "lam", "L")


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class Block:
    """``[block]``: the scenario's table of this model's parameters."""

    m: float = 1.0  # the block's mass [kg]
    k: float = 20.0  # the spring [N/m]
    c: float = 2.0  # its damper [N s/m]
    Fn: float = 10.0  # the brush's normal load [N]
    sigma0: float = 100.0  # bristle stiffness per unit load [1/m]
    mu: float = 0.5  # friction level μ [-]
    lam: float = 50.0  # transport speed λ [1/s]: the belt's bristles cross the patch in 1/λ
    L: float = 0.05  # the patch's length [m] (the recording draws it)

    def __post_init__(self) -> None:
        positive(self, "m", "Fn", "sigma0", "mu", "lam", "L")
        nonnegative(self, "k", "c")
        for name in FIELDS:
            at_most(self, name, 1e6)


def block_system(blocks: list[Block]) -> System:
    """The block as a ``System`` with a leading batch axis over ``blocks``."""
    p = {n: stack(blocks, n, 1) for n in FIELDS}  # each (B, 1)
    B = len(blocks)
    m, k, c = p["m"][:, 0], p["k"][:, 0], p["c"][:, 0]
    zero, one = np.zeros(B), np.ones(B)
    A1 = np.stack([np.stack([zero, one], -1), np.stack([-k / m, -c / m], -1)], -2)  # (B, 2, 2)
    G1 = np.stack([zero, 1.0 / m], -1)[:, :, None]  # (B, 2, 1)
    A2 = np.tile(np.array([[0.0, 1.0]]), (B, 1, 1))  # v = w − u
    G2 = -np.ones((B, 1, 1))
    gain = (-p["Fn"] * p["sigma0"])[:, None, :]  # (B, 1, 1): K1(ξ) = −Fn σ0
    s_mu = p["sigma0"] / p["mu"]

    def K1(xi: np.ndarray) -> np.ndarray:  # ξ (n,) or (B, n) → (B, n, 1, 1)
        return (gain * np.ones_like(np.asarray(xi, float))[..., None])[..., None]

    return System(
        A1=A1,
        A2=A2,
        G1=G1,
        G2=G2,
        Lambda=p["lam"],
        Sigma=lambda v: -s_mu * np.abs(v),  # diagonal: one value per patch
        K1=K1,
        names={c.name: (c.key, c.index) for c in COLUMNS if c.export},
    )


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class Friction(FrictionTable):
    """θ of the one patch."""

    theta_1: Steps = ((0.0, 1.0), (6.0, 1.6))


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class Inputs(InputsTable):
    """The belt's speed u(t) [m/s]."""

    belt: Steering = Steering(offset=0.2, amplitude=(0.6,), omega=(2.0,))


C = Column
COLUMNS = (
    C("x", "X", 0, "x true", "m", "states/x", FRONT, width=THIN),
    C("x_hat", "X_hat", 0, "x estimate", "m", "states/x", FRONT),
    C("w", "X", 1, "w true", "m/s", "states/w", REAR, width=THIN),
    C("w_hat", "X_hat", 1, "w estimate", "m/s", "states/w", REAR),
    C("u", "U", 0, "belt speed u", "m/s", "steering", FRONT),
    C("du", "U_rate", 0, "du/dt", "m/s²", ""),
    C("theta_1", "theta", 0, "θ true", "", "theta/brush", FRONT, width=THIN),
    C("theta_hat_1", "theta_hat", 0, "θ estimate", "", "theta/brush", FRONT),
    C("F", "K1z", 0, "F true", "N", "forces/brush", FRONT, width=THIN),
    C("F_hat", "K1z_hat", 0, "F estimate", "N", "forces/brush", FRONT),
    C("Y1", "Y1", 0, "Y1 = slip v", "m/s", "measurements/Y1", FRONT),
    C("Y2", "Y2", 0, "Y2", "m/s²", "measurements/Y2", FRONT),
    C("Y1_hat", "Y1_hat", 0, "Y1 predicted", "m/s", "measurements/Y1/predicted", HAT),
    C("Y2_hat", "Y2_hat", 0, "Y2 predicted", "m/s²", "measurements/Y2/predicted", HAT),
    *NORMS_AND_PE,
    C("phi_f_1", "phi_f", 0, "phi_f", "", "estimator/phi_f", DARK, export=False),
)
del C

MODEL = Model(
    name="belt_block",
    title="a block on a spring, dragged by a belt through a brush (two states, one patch, one input)",
    section="block",
    params=Block,
    friction=Friction,
    inputs=Inputs,
    system=block_system,
    columns=COLUMNS,
    patches=(Patch("brush", "", FRONT, HAT, z_scale=10.0, y_tick=5.0),),
    patch_lengths=lambda b: (b.L,),
    views={"states": "x [m] blue, w [m/s] red", "inputs": "belt speed u [m/s]", "forces": "brush force F [N]"},
    defaults={
        "initial": {"X": [0.0, 0.0], "z": [0.0], "X_hat": [0.05, 0.0], "z_hat": [0.0], "theta_hat": [0.5]},
        # A2 is not square (two states, one patch), so the observer gain is given: with
        # it A1 + L1 A2 = [[0, 1], [−k/m, −c/m − 20]] is Hurwitz
        "observer": {"L1": [[0.0], [-20.0]], "rho": 20.0, "psi": 20.0, "Gamma": [500.0]},
        "sensors": {"noise_Y1": [0.0], "noise_Y2": [0.0]},
        "lyapunov": {"P": [1.0, 1.0]},
    },
)
