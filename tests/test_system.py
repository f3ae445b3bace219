"""The general class of the paper, used from Python: validation, and a system with
nz = 1 and h1, K2, K3 all nonzero whose observer converges under PE."""

import dataclasses
import math

import numpy as np
import pytest

from rollobs_app.core.driver import simulate
from rollobs_app.core.problem import Problem
from rollobs_app.core.signals import Schedule
from rollobs_app.core.system import System, check_hurwitz, observer_gain_from_q
from rollobs_app.errors import SystemDataError


def scalar_system(**over):
    """nX = nz = nU = 1: a rigid body on one bristle patch with every term of the class."""
    kw = dict(
        A1=[[-1.0]],
        A2=[[1.0]],
        G1=[[-0.01]],
        G2=[[-1.0]],
        Lambda=[100.0],
        Sigma=lambda v: -50.0 * np.abs(v),
        K1=lambda xi: (80.0 * np.exp(-xi))[..., None, None] * np.ones((1, 1)),
        K2=[[5.0]],
        K3=lambda xi: (3.0 * np.ones_like(xi))[..., None, None] * np.ones((1, 1)),
        h1=lambda v: 0.5 * np.tanh(v),
        h2=lambda v: 2.0 * v,
        h2_inv=lambda y: 0.5 * y,
        dh2=lambda v: np.full_like(v, 2.0),
    )
    kw.update(over)
    return System(**kw)


def inputs(t):
    u = 0.3 * np.sin(3 * t) + 0.2 * np.sin(7.1 * t)
    du = 0.9 * np.cos(3 * t) + 1.42 * np.cos(7.1 * t)
    return np.array([[u]]), np.array([[du]])


@pytest.mark.integration  # a whole convergence run on the NumPy engine
def test_general_system_with_h1_K2_K3_converges():
    sys_ = scalar_system()
    L1 = observer_gain_from_q(sys_, 30.0)
    p = Problem(
        system=sys_,
        inputs=inputs,
        theta=Schedule([(((0.0, 1.5),),)]),
        X0=[0.8],
        z0=[0.05],
        X_hat0=[0.0],
        z_hat0=[0.0],
        theta_hat0=[0.0],
        L1=L1,
        rho=20.0,
        psi=20.0,
        Gamma=[[2000.0]],
        dt=1e-3,
        segments_per_step=8,
    )
    tr = simulate(p, 8.0)
    assert tr.status == "finished"
    assert abs(tr.theta_hat[-1, 0] - 1.5) < 0.015  # PE holds: θ̂ → θ
    assert tr.norm_err[-1] < 1e-3 * tr.norm_err[0]  # and the observer error decays
    assert np.all(tr.pe_level[tr.t > 2.0] > 0)
    names = tr.series()
    assert {"X_1", "X_hat_1", "theta_hat_1", "norm_err"} <= set(names)
    # the terms are really there: switching them off changes the run
    tr0 = simulate(dataclasses.replace(p, system=scalar_system(K2=None, K3=None, h1=None)), 1.0)
    assert np.abs(tr0.X[:, 0] - tr.X[:1001, 0]).max() > 1e-4  # ≫ the discretisation error (~1e-7)


@pytest.mark.unit
def test_upwind_handles_the_general_system():
    sys_ = scalar_system()
    p = Problem(
        system=sys_,
        inputs=inputs,
        theta=Schedule([(((0.0, 1.5),),)]),
        X0=[0.8],
        z0=[0.0],
        X_hat0=[0.0],
        z_hat0=[0.0],
        theta_hat0=[0.0],
        L1=observer_gain_from_q(sys_, 30.0),
        rho=20.0,
        psi=20.0,
        Gamma=[[2000.0]],
        scheme="upwind",
        dt=2e-4,
        dxi=0.05,
    )
    ref = dataclasses.replace(p, scheme="characteristics", dt=1e-3, substep_tol=math.inf)
    a, b = simulate(p, 1.0, output_every=5), simulate(ref, 1.0)
    assert np.abs(a.X[:, 0] - b.X[:, 0]).max() < 0.02  # first-order scheme, close to the second-order one


@pytest.mark.parametrize(
    "field, value, match",
    [
        ("Lambda", [-1.0], "Lambda must be positive"),
        ("A2", [[1.0, 2.0]], "A2 has shape"),
        ("G1", [[np.nan]], "non-finite"),
        ("h2_inv", lambda y: y, "not the inverse"),
        ("Sigma", lambda v: np.zeros((3,)), "Sigma"),
    ],
)
@pytest.mark.unit
def test_bad_systems_are_rejected(field, value, match):
    with pytest.raises(SystemDataError, match=match):
        scalar_system(**{field: value})


@pytest.mark.unit
def test_non_hurwitz_gain_is_rejected():
    sys_ = scalar_system()
    with pytest.raises(SystemDataError, match="not Hurwitz"):
        check_hurwitz(sys_, np.array([[2.0]]))
    check_hurwitz(sys_, observer_gain_from_q(sys_, 5.0))
