"""The observer's side of the cascade at one point in time (docs/model.md): what the
measurements give the estimator (Theorem 3.1), and the adaptive observer
(eq:SystemsODEObs, eq:SystemsPDEObs). Each returns a dict of the quantities the step
needs at that point; shapes have the batch axis B first. The plant and its
measurements are ``plant``."""

from __future__ import annotations

import numpy as np

from .estimator import Estimator
from .plant import drive_rest
from .system import System, mv

Array = np.ndarray


def estimator_inputs(
    system: System,
    estimator: Estimator,
    Y1m: Array,
    Y2m: Array,
    vm: Array | None = None,
    S: Array | None = None,
    phi: Array | None = None,
) -> dict:
    """What the measurements give the estimator and observer: v = h2⁻¹(Y1), Σ(v), and
    the filter inputs from Z1 = 1ᵀY1, Z2 = 1ᵀY2 and the regressor phi. Exact
    measurements pass the plant's v, Σ(v) and phi, which they equal."""
    if vm is None:
        vm = system.h2_inv(Y1m)
        S = system.Sigma(vm)
        phi = system.phi(vm, Y1m, S)
    Z1 = Y1m.sum(axis=-1, keepdims=True)
    u = estimator.filter_input(Z1, Y2m.sum(axis=-1, keepdims=True), phi)
    return dict(vm=vm, S=S, Z1=Z1, u=u, Y1=Y1m, Y2=Y2m)


def observer(
    system: System, T_hat, L1: Array, m: dict, z_hat: Array, U: Array, theta_hat: Array, a_hat: Array | None = None
) -> dict:
    """The observer's drive (eq:SystemsODEObs): dX̂/dt = (A1 + L1 A2) X̂ + G1 𝒦1[ẑ] + g_rest,
    g_rest = −L1 (h2⁻¹(Y1) − G2 U) + G1 rest, rest = Θ̂ Σ 𝒦2[ẑ] + h1 (None if the system
    has neither), with 𝒦1[ẑ] split by component as in ``plant``; â = Θ̂ Σ(h2⁻¹(Y1)) and
    Y1 drive ẑ (eq:SystemsPDEObs)."""
    vm = m["vm"]
    if a_hat is None:
        a_hat = system.source(theta_hat, vm, m["S"])
    C = T_hat.contributions(T_hat.W1, z_hat)
    rest = drive_rest(system, T_hat, z_hat, a_hat, vm)
    g_rest = -mv(L1, vm - mv(system.G2, U))
    if rest is not None:
        g_rest = g_rest + mv(system.G1, rest)
    return dict(m, a_hat=a_hat, C=C, K1z_hat=C.sum(axis=-1), g_rest=g_rest, rest=rest)
