"""The whole cascade (plant, measurements, estimator, observer): measured orders, the
behaviour the paper reports, the speed mismatch, no excitation, divergence."""

import dataclasses
import math

import numpy as np
import pytest

from rollobs_app.core import metrics
from rollobs_app.core.driver import run
from rollobs_app.core.simulation import Simulation
from rollobs_app.scenario import simulate_scenario


def solve(scenario, dt, duration, every_s, extra=None, **problem_kw):
    """X and θ̂ sampled every ``every_s`` seconds, with substeps off unless asked."""
    sc = scenario.edits({"numerics.dt": dt, "run.duration": duration, "run.output_rate": 1.0 / every_s} | (extra or {}))
    p = dataclasses.replace(sc.problem(), **({"substep_tol": math.inf} | problem_kw))
    tr = run(Simulation(p), duration, output_every=sc.output_every)[0]
    return np.concatenate([tr.X, tr.theta_hat], axis=1)


def measured_order(scenario, dts, ref_dt, duration, every_s, **kw):
    ref = solve(scenario, ref_dt, duration, every_s, **kw)
    errs = [np.abs(solve(scenario, dt, duration, every_s, **kw) - ref).max() for dt in dts]
    slope = np.polyfit(np.log(dts), np.log(errs), 1)[0]
    return slope, errs


@pytest.mark.unit
def test_order_characteristics_smooth(paper):
    """Second order on a smooth case: the vehicle starts straight, z0 = 0 (compatible)."""
    smooth = paper.edits({"initial.z": [0.0, 0.0], "initial.X": [0.0, 0.0]})
    slope, errs = measured_order(smooth, [1e-3, 5e-4, 2.5e-4], 6.25e-5, 0.5, 1e-3)
    assert 1.85 < slope < 2.2, (slope, errs)


@pytest.mark.unit
def test_order_characteristics_paper_case(paper):
    """Second order on the paper's case, jump in the initial profile included."""
    case = paper.edit("numerics.segments_per_step", 8)
    slope, errs = measured_order(case, [2.5e-4, 1.25e-4, 6.25e-5], 1.5625e-5, 0.03, 2.5e-4)
    assert 1.8 < slope < 2.4, (slope, errs)


@pytest.mark.unit
def test_order_upwind_paper_case(paper):
    """The paper's upwind scheme is first order (Δt ∝ Δξ at fixed CFL)."""
    dxis = [0.04, 0.02, 0.01]
    lam = 222.2
    runs = {}
    for dxi in dxis + [0.0025]:
        dt = 0.4 * dxi / lam
        dt = 0.05 / round(0.05 / dt)  # an integer number of steps per 50 ms output
        runs[dxi] = solve(paper, dt, 0.2, 0.05, {"numerics.scheme": "upwind", "numerics.dxi": dxi})
    errs = [np.abs(runs[d] - runs[0.0025]).max() for d in dxis]
    slope = np.polyfit(np.log(dxis), np.log(errs), 1)[0]
    assert 0.8 < slope < 1.3, (slope, errs)


@pytest.mark.unit
def test_paper_behaviour(paper_traj):
    """Section 4.2: θ̂ close to [1.2, 0.8] before 2 s, to [0.6, 0.4] before ~8–9 s;
    ‖(X̃, z̃)‖ near zero within ~0.25 s."""
    at2 = metrics.convergence_times(paper_traj, 0.02)
    assert at2[0]["theta"] == [1.2, 0.8] and at2[0]["t_converged"] < 2.0
    at5 = metrics.convergence_times(paper_traj, 0.05)
    assert at5[1]["theta"] == [0.6, 0.4] and at5[1]["t_converged"] < 9.0
    i = np.searchsorted(paper_traj.t, 0.3)
    assert np.all(paper_traj.norm_err[i:] < 0.01 * paper_traj.norm_err[0])
    assert paper_traj.status == "finished"


@pytest.mark.unit
def test_measurements_are_consistent(paper_traj):
    """Y1 = h2(v) = 2v and Y2 − dY1/dt = Θ Λ Σ Λ⁻¹ Y1 (eq:Y1, eq:Y2), the derivative exact."""
    tr = paper_traj
    vy, r, d1 = tr.X[:, 0], tr.X[:, 1], tr.U[:, 0]
    np.testing.assert_allclose(tr.Y1[:, 0], 2 * (vy + 1.0 * r - 20.0 * d1), rtol=1e-12, atol=1e-12)
    t = tr.t
    dY1 = (tr.Y1[2:] - tr.Y1[:-2]) / (t[2:, None] - t[:-2, None])  # central differences, O(h²)
    sigma = np.array([165.0, 415.0])
    source = tr.theta * sigma * np.abs(tr.Y1 / 2) * tr.Y1  # −Θ Σ(v) Y1 with Σ = −σ|v|
    # away from the initial transient and from t = 5 s, where dY1/dt has a kink that
    # central differences do not resolve
    keep = (t[1:-1] > 1.0) & (np.abs(t[1:-1] - 5.0) > 2e-3)
    np.testing.assert_allclose((tr.Y2 + source)[1:-1][keep], dY1[keep], atol=2e-3 * np.abs(dY1[keep]).max())


@pytest.mark.unit
def test_speed_mismatch(paper, paper_traj):
    """θ̂ depends only on Y1, Y2, so v̂x = 0.8 vx leaves it unchanged; the state error stays small."""
    tr = simulate_scenario(paper.edit("observer.vx_hat_ratio", 0.8))
    np.testing.assert_array_equal(tr.theta_hat, paper_traj.theta_hat)
    i = np.searchsorted(tr.t, 0.3)
    assert np.all(tr.norm_err[i:] < 0.02 * tr.norm_err[0])
    assert tr.norm_err[i:].max() > paper_traj.norm_err[i:].max()  # the mismatch does cost something


@pytest.mark.unit
def test_no_excitation(paper):
    """Constant steering: pe_level decays, θ̂ does not converge, but θ̂ᵀphi_f ≈ θᵀphi_f."""
    from rollobs_app.scenario import load, resolve

    tr = simulate_scenario(load(resolve("no_excitation")))
    assert tr.pe_level[-1] < 1e-3 * tr.pe_level.max()
    rel = np.linalg.norm(tr.theta_hat - tr.theta, axis=1) / np.linalg.norm(tr.theta, axis=1)
    assert np.all(rel[tr.t > 5.0] > 0.2)
    pf = tr.phi_f[-1]
    assert abs(tr.theta_hat[-1] @ pf - tr.theta[-1] @ pf) < 0.01 * abs(tr.theta[-1] @ pf)


@pytest.mark.unit
def test_divergence_is_reported_with_last_finite_state(paper):
    """Absurd gains: the run stops with "diverged at t = …", keeping finite values."""
    bad = paper.edits(
        {
            "observer.Gamma": [1e12, 1e12],
            "observer.psi": 0.01,
            "run.duration": 2.0,
            "numerics.scheme": "upwind",
            "numerics.dt": 5e-5,
        }
    )
    tr = simulate_scenario(bad)
    assert tr.status == "diverged" and tr.message.startswith("diverged at t = ")
    assert tr.t[-1] < 2.0
    for key in ("X", "X_hat", "theta_hat"):
        assert np.all(np.isfinite(tr.data[key]))


@pytest.mark.unit
def test_pose_integrates_heading(paper_traj):
    """The display-only pose: dψ/dt = r (trapezoidal rule against the recorded r)."""
    tr = paper_traj
    psi = np.concatenate([[0.0], np.cumsum(0.5 * (tr.X[1:, 1] + tr.X[:-1, 1]) * np.diff(tr.t))])
    np.testing.assert_allclose(tr.pose[:, 0], psi, atol=1e-4)
    assert tr.pose[-1, 1] > 150  # x ≈ vx t


@pytest.mark.unit
def test_sensor_noise_is_seeded_and_sampling_holds(paper):
    """Noise on Y1, Y2 comes from a seeded generator; sample-and-hold keeps each sample."""
    base = paper.edits({"run.duration": 0.5, "sensors.noise_Y1": [0.05, 0.05], "sensors.noise_Y2": [1.0, 1.0]})
    a, b = simulate_scenario(base), simulate_scenario(base)
    c = simulate_scenario(base.edit("run.seed", 1))
    np.testing.assert_array_equal(a.Y1, b.Y1)
    assert np.abs(a.Y1 - c.Y1).max() > 0.01
    exact = simulate_scenario(paper.edit("run.duration", 0.5))
    resid = (a.Y1 - exact.Y1)[1:]
    assert 0.03 < resid.std() < 0.07  # the plant is the same: the residual is the noise
    held = simulate_scenario(paper.edits({"run.duration": 0.5, "sensors.sample_rate": 20.0}))
    k = np.floor(held.t * 20.0 + 1e-9)
    for sample in np.unique(k):
        block = held.Y1[k == sample]
        assert np.all(block == block[0])  # constant between samples
    assert len(np.unique(held.Y1[:, 0])) == len(np.unique(k))


@pytest.mark.unit
def test_stribeck_friction_is_selectable(paper):
    """μ(v) = μ_c + (μ_s − μ_c) exp(−|v/v_s|) enters Σ(v): the forces change, θ̂ still converges."""
    from rollobs_app.models.vehicle.model import Mu, Vehicle, vehicle_system

    mu = Mu(kind="stribeck", mu_c=(0.7, 0.7), mu_s=(1.0, 1.0), v_s=(1.5, 1.5))
    np.testing.assert_allclose(mu(np.array([0.0, 1.5])), [1.0, 0.7 + 0.3 * np.exp(-1.0)])
    sys_ = vehicle_system(Vehicle(mu=mu))
    v = np.array([2.0, -0.5])
    np.testing.assert_allclose(sys_.Sigma(v), -np.array([165.0, 415.0]) * np.abs(v) / mu(v))
    s = paper.edits(
        {
            "vehicle.mu.kind": "stribeck",
            "vehicle.mu.mu_c": [0.7, 0.7],
            "vehicle.mu.v_s": [1.5, 1.5],
            "run.duration": 4.0,
            "friction.theta_1": [[0.0, 1.2]],
            "friction.theta_2": [[0.0, 0.8]],
        }
    )
    tr = simulate_scenario(s)
    assert metrics.convergence_times(tr, 0.05)[0]["t_converged"] is not None


@pytest.mark.integration  # a whole convergence run on the NumPy engine
def test_coupled_sigma_needs_the_general_fallback():
    """A Σ coupling components: the characteristics scheme refuses it, upwind runs it."""
    from rollobs_app.core.driver import simulate
    from rollobs_app.core.problem import Problem
    from rollobs_app.core.signals import Schedule
    from rollobs_app.core.system import System, observer_gain_from_q

    def Sigma(v):
        s = -40.0 * np.abs(v)
        out = s[..., :, None] * np.eye(2)
        out[..., 0, 1] = out[..., 1, 0] = 0.2 * s[..., 0]
        return out

    sys_ = System(
        A1=-np.eye(2),
        A2=np.eye(2),
        G1=-0.01 * np.eye(2),
        G2=-np.eye(2),
        Lambda=[100.0, 150.0],
        Sigma=Sigma,
        sigma_diagonal=False,
        K1=lambda xi: np.exp(-xi)[..., None, None] * np.eye(2) * 50.0,
    )

    def inputs(t):
        return (
            np.array([[0.3 * np.sin(2 * t), 0.2 * np.cos(3 * t)]]),
            np.array([[0.6 * np.cos(2 * t), -0.6 * np.sin(3 * t)]]),
        )

    kw = dict(
        system=sys_,
        inputs=inputs,
        theta=Schedule([(((0.0, 1.0),), ((0.0, 2.0),))]),
        X0=[0.5, 0.0],
        z0=[0.0, 0.0],
        X_hat0=[0.0, 0.0],
        z_hat0=[0.0, 0.0],
        theta_hat0=[0.0, 0.0],
        L1=observer_gain_from_q(sys_, 20.0),
        rho=10.0,
        psi=10.0,
        Gamma=1000.0 * np.eye(2),
    )
    with pytest.raises(ValueError, match="diagonal Sigma"):
        Problem(**kw)
    tr = simulate(Problem(**kw, scheme="upwind", dt=1e-4, dxi=0.02), 2.0, output_every=10)
    assert tr.status == "finished" and tr.norm_err[-1] < 0.05 * tr.norm_err[0]
