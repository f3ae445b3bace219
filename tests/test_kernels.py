"""Each compiled kernel (``core.kernels``) against the NumPy function it mirrors, on
random inputs: the steering, Σ and the source term Θ Σ(v), the sensor read, the
estimator step, both transport steps and the functional's contributions, the rest of
the drive (K3 and h1), and a plant substep and an observer substep of the paper's
vehicle and of the LuGre wheel from a random state. The end-to-end parity of whole
runs is ``tests/test_compiled.py``'s.

Where only the order of operations differs (NumPy's vectorised sums, LAPACK, its own
sin), the two agree to rounding: TOL of each quantity's size."""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rollobs_app import scenario as sc
from rollobs_app.core import compiled
from rollobs_app.core.estimator import Estimator, EstimatorState
from rollobs_app.core.plant import Sensor, drive_rest
from rollobs_app.core.signals import Steering, SteeringBank
from rollobs_app.core.simulation import Simulation
from rollobs_app.core.transport import Characteristics, Upwind

pytestmark = pytest.mark.unit

TOL = 1e-12
SETTINGS = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


@pytest.fixture(scope="module")
def k():
    return compiled.kernels()


def close(a, b, tol=TOL):
    a, b = np.asarray(a, float), np.asarray(b, float)
    scale = max(1.0, float(np.max(np.abs(b), initial=0.0)))
    assert a.shape == b.shape
    np.testing.assert_allclose(a, b, rtol=0, atol=tol * scale)


real = st.floats(-2.0, 2.0, allow_nan=False)
pos = st.floats(0.1, 3.0, allow_nan=False)


@st.composite
def steering(draw):
    kind = draw(st.sampled_from(["sines", "lane_change", "chirp", "table"]))
    offset = draw(real)
    if kind == "sines":
        n = draw(st.integers(0, 3))
        return Steering(
            kind=kind,
            amplitude=tuple(draw(real) for _ in range(n)),
            omega=tuple(draw(pos) for _ in range(n)),
            phase=tuple(draw(real) for _ in range(n)),
            offset=offset,
        )
    if kind == "lane_change":
        amp = tuple(draw(real) for _ in range(draw(st.integers(1, 2))))
        return Steering(
            kind=kind, amplitude=amp, start=draw(pos), durations=(draw(pos), draw(pos), draw(pos)), offset=offset
        )
    if kind == "chirp":
        return Steering(
            kind=kind,
            amplitude=(draw(real),),
            start=draw(pos),
            f0=draw(pos),
            f1=draw(pos),
            sweep_time=draw(pos),
            sweep=draw(st.sampled_from(["linear", "log"])),
            offset=offset,
        )
    times = np.cumsum([draw(pos) for _ in range(draw(st.integers(1, 4)))])
    return Steering(kind=kind, points=tuple((float(t), draw(real)) for t in times), offset=offset)


@SETTINGS
@given(
    members=st.lists(st.tuples(steering(), steering()), min_size=1, max_size=3),
    t=st.floats(0.0, 12.0),
    edit=st.none() | st.tuples(st.floats(0.0, 6.0), pos),
)
def test_steer_is_the_steering_bank(k, members, t, edit):
    """``steer`` against ``SteeringBank.__call__``, every kind, with the ramp of an edit."""
    bank = SteeringBank(members, ramp=0.0 if edit is None else edit[1])
    if edit is not None:
        before = SteeringBank([(Steering(amplitude=(0.1,), omega=(1.0,)),) * 2] * len(members))
        bank = bank.edited_from(before, edit[0])
    U, rate = bank(t)
    sp = bank.record()
    for b in range(len(members)):
        u, r = np.empty(2), np.empty(2)
        k.steer(sp, b, t, u, r)
        close(u, U[b])
        close(r, rate[b], 1e-11)


@pytest.fixture(scope="module")
def paper():
    return sc.load(sc.resolve("paper_mu_split"))


@SETTINGS
@given(
    v=st.lists(st.floats(-5.0, 5.0), min_size=2, max_size=2),
    theta=st.lists(pos, min_size=2, max_size=2),
    stribeck=st.booleans(),
)
def test_sigma_and_the_source_are_the_systems(k, paper, v, theta, stribeck):
    """``sigma`` against ``CompiledForm.sigma`` and ``System.Sigma``; ``source`` against
    ``System.source``."""
    scenario = sc.load(sc.resolve("stribeck")) if stribeck else paper
    sys_ = scenario.problem().system
    v, theta = np.array(v), np.array(theta)
    S, a = np.empty(2), np.empty(2)
    k.sigma(sys_.compiled.record(1, 2, False), 0, v, S)
    close(S, sys_.Sigma(v[None])[0])
    close(S, sys_.compiled.sigma(v[None])[0])
    k.source(theta, S, a)
    close(a, sys_.source(theta[None], v[None])[0])


@pytest.fixture(scope="module")
def wheels():
    """The LuGre wheel (K3, h1, Σ with α = 0.5) with each pressure distribution."""
    return {name: sc.load(sc.resolve(name)) for name in ("lugre_traction", "lugre_slip_sine")}


@SETTINGS
@given(
    v=st.floats(-5.0, 5.0),
    theta=pos,
    z=st.lists(st.floats(-0.05, 0.05), min_size=3, max_size=3),
    name=st.sampled_from(["lugre_traction", "lugre_slip_sine"]),
    scheme=st.sampled_from(["characteristics", "upwind"]),
)
def test_sigma_with_its_exponent_and_the_rest_of_the_drive_are_the_systems(k, wheels, v, theta, z, name, scheme):
    """``sigma`` with a Stribeck exponent α ≠ 1 against ``System.Sigma``;
    ``contributions_both`` against ``_Grid.contributions`` of the K1 and the K3 weights, and
    ``drive_rest``, Θ Σ(v) 𝒦2[z] + h1(v), against ``plant.drive_rest``, on a random smooth
    profile (both pressure distributions, both grids)."""
    scenario = wheels[name]
    if scheme == "upwind":
        scenario = scenario.edits({"numerics.scheme": "upwind", "numerics.dt": 2e-4})
    sim = Simulation(scenario.problem(), engine="numpy")
    sys_, T = sim.problem.system, sim.T
    form, g = compiled.params(sim).form, T.record(1)
    assert form.rest and form.alpha[0, 0] != 1.0
    vv = np.array([v])
    S, a, rest = np.empty(1), np.empty(1), np.empty(1)
    k.sigma(form, 0, vv, S)
    close(S, sys_.Sigma(vv[None])[0])
    k.source(np.array([theta]), S, a)
    xi = T.points
    prof = z[0] * xi + z[1] * xi**2 + z[2] * np.sin(3.0 * xi)
    C, C3 = np.empty((1, 1)), np.empty((1, 1))
    k.contributions_both(g.W1[0], g.mask[0], g.W3[0], g.mask3[0], prof[0], C, C3)
    close(C, T.contributions(T.W1, prof)[0])
    close(C3, T.contributions(T.W3, prof)[0])
    k.drive_rest(C3, a, form.h1[0], vv, rest)
    close(rest, drive_rest(sys_, T, prof, a[None], vv[None])[0])


@SETTINGS
@given(
    X=st.floats(15.0, 25.0),
    X_hat=st.floats(15.0, 25.0),
    z=st.floats(-0.05, 0.05),
    theta_hat=pos,
    kk=st.sampled_from([1, 2, 4, 16]),
    t=st.floats(0.0, 9.0),
    name=st.sampled_from(["lugre_traction", "lugre_slip_sine"]),
    scheme=st.sampled_from(["characteristics", "upwind"]),
)
def test_a_substep_of_the_lugre_wheel_is_the_simulations(k, wheels, X, X_hat, z, theta_hat, kk, t, name, scheme):
    """As for the vehicle, a plant substep and an observer substep from a random state,
    of a model with K3, h1 and a Stribeck exponent: the rest of the drive, the plant's and
    the observer's, and everything it moves."""
    scenario = wheels[name]
    if scheme == "upwind":
        scenario = scenario.edits({"numerics.scheme": "upwind", "numerics.dt": 2e-4})
    substeps_agree(k, scenario, (X,), (X_hat,), (z,), (theta_hat,), kk, t)


@SETTINGS
@given(
    std=st.tuples(st.floats(0.0, 0.5), st.floats(0.0, 0.5)),
    rate=st.sampled_from([0.0, 100.0, 450.0]),
    seed=st.integers(0, 2**16),
)
def test_the_sensor_read_is_the_sensors(k, std, rate, seed):
    """``draw`` and ``read_sensor`` against ``Sensor.tick`` and ``Sensor.read`` over a run of
    steps, noise and sample-and-hold included: the same numbers (the same pool)."""
    B, nz, h = 2, 2, 5e-4
    sensor = Sensor.new((np.full((B, nz), std[0]), np.full((B, nz), std[1])), rate, [seed, seed + 1])
    sensor.reserve(200)
    r = sensor.record()
    r = r._replace(pos=r.pos.copy())  # the kernels advance their own position, not the sensor's
    rng = np.random.default_rng(seed)
    for n in range(40):
        t = n * h
        Y1, Y2 = rng.normal(size=(B, nz)), rng.normal(size=(B, nz))
        sensor.tick()
        measured = sensor.read(t, Y1, Y2)
        for b in range(B):
            if r.noisy and r.rate == 0:
                k.draw(r, b)
            Y1m, Y2m = np.empty(nz), np.empty(nz)
            got = k.read_sensor(r, b, t, Y1[b], Y2[b], Y1m, Y2m)
            assert got == (measured is not None)
            if got:
                assert np.array_equal(Y1m, measured[0][b]) and np.array_equal(Y2m, measured[1][b])


@SETTINGS
@given(
    nz=st.sampled_from([1, 2]),
    vartheta=st.sampled_from([0.0, 0.5, 1.0]),
    seed=st.integers(0, 2**16),
    h=st.floats(1e-5, 1e-2),
)
def test_the_estimator_step_is_the_estimators(k, nz, vartheta, seed, h):
    """``estimator_step`` against ``Estimator.step`` from a random state."""
    rng = np.random.default_rng(seed)
    rho, psi = rng.uniform(1, 50, (1, 1)), rng.uniform(1, 50, (1, 1))
    Gamma = np.diag(rng.uniform(10, 5000, nz))[None]
    est = Estimator(rho, psi, Gamma, vartheta)
    phi_f = rng.normal(size=(1, nz))
    s0 = EstimatorState(
        rng.normal(size=(1, 2 + nz)),
        rng.normal(size=(1, nz * nz + nz)),
        rng.normal(size=(1, nz)),
        rng.normal(size=(1, nz, nz)),
        phi_f / (1 + (phi_f**2).sum()),
    )
    u0, u1 = rng.normal(size=(1, 2 + nz)), rng.normal(size=(1, 2 + nz))
    Z1 = rng.normal(size=(1, 1)), rng.normal(size=(1, 1))
    s1 = est.step(s0, u0, u1, Z1, h)
    filt, RQ, th, Pm, pv = (a[0].copy() for a in (s0.filters, s0.RQ, s0.theta_hat, s0.P, s0.p))
    k.estimator_step(
        h,
        vartheta,
        rho[0, 0],
        psi[0, 0],
        Gamma[0],
        filt,
        RQ,
        th,
        Pm,
        pv,
        u0[0],
        u1[0],
        Z1[0][0, 0],
        Z1[1][0, 0],
        np.empty(2 * nz * nz + 4 * nz),
    )
    for got, want in ((filt, s1.filters), (RQ, s1.RQ), (th, s1.theta_hat), (Pm, s1.P), (pv, s1.p)):
        close(got, want[0], 1e-10)


def _kernel(xi):
    """A smooth 𝒦1 kernel with cross terms, (n, 2, 2)."""
    xi = np.asarray(xi)[..., None, None]
    return np.exp(-xi) * np.array([[1.0, 0.3], [-0.2, 0.7]])


@SETTINGS
@given(
    lam=st.tuples(st.floats(5.0, 60.0), st.floats(5.0, 60.0)),
    kk=st.sampled_from([1, 2, 4]),
    coef=st.lists(st.floats(-30.0, 5.0), min_size=8, max_size=8),
    seed=st.integers(0, 2**16),
)
def test_the_characteristics_step_and_contributions_are_the_grids(k, lam, kk, coef, seed):
    """``characteristics_step`` against ``Characteristics.step``, ``contributions`` against
    ``_Grid.contributions``."""
    T = Characteristics(np.array([lam]), 5e-4, 16, K1=_kernel, xi_out=np.linspace(0, 1, 5))
    g = T.record(1)
    z = np.random.default_rng(seed).normal(size=T.points.shape)
    a0, b0, a1, b1 = (np.array([coef[2 * q : 2 * q + 2]]) for q in range(4))
    want = T.step(z, a0, b0, a1, b1, kk)
    out = np.empty(z.shape[1:])
    k.characteristics_step(z[0], out, a0[0], b0[0], a1[0], b1[0], kk, g.m, g.tau, g.frac)
    close(out, want[0])
    C = np.empty((2, 2))
    k.contributions(g.W1[0], g.mask[0], want[0], C)
    close(C, T.contributions(T.W1, want)[0])


@SETTINGS
@given(
    lam=st.tuples(st.floats(1.0, 30.0), st.floats(1.0, 30.0)),
    kk=st.sampled_from([1, 2]),
    coef=st.lists(st.floats(-30.0, 5.0), min_size=4, max_size=4),
    seed=st.integers(0, 2**16),
)
def test_the_upwind_step_is_the_grids(k, lam, kk, coef, seed):
    """``upwind_step`` against ``Upwind.step`` (diagonal source)."""
    dt = 1e-3
    T = Upwind(np.array([lam]), dt, 0.02, K1=_kernel, xi_out=np.linspace(0, 1, 5))
    g = T.record(1)
    z = T.init(np.random.default_rng(seed).normal(size=(1, 2)))
    a0, b0 = np.array([coef[:2]]), np.array([coef[2:]])
    want = T.step(z, a0, b0, a0, b0, kk)
    out = np.empty(z.shape[1:])
    k.upwind_step(z[0], out, a0[0], b0[0], g.lam[0], dt, kk)
    close(out, want[0])


@SETTINGS
@given(
    X=st.tuples(st.floats(-4, 4), st.floats(-1, 1)),
    X_hat=st.tuples(st.floats(-4, 4), st.floats(-1, 1)),
    z=st.tuples(st.floats(-0.5, 0.5), st.floats(-0.5, 0.5)),
    theta_hat=st.tuples(pos, pos),
    kk=st.sampled_from([1, 2, 4, 16]),
    t=st.floats(0.0, 9.0),
    scheme=st.sampled_from(["characteristics", "upwind"]),
)
def test_a_plant_substep_and_an_observer_substep_are_the_simulations(k, paper, X, X_hat, z, theta_hat, kk, t, scheme):
    """``_plant_substep`` then ``_observer_substep`` against ``Simulation._plant_substep``
    and ``Simulation._observer_substep`` from a random state of the paper's vehicle: the
    plant's end point, the measurements, the estimator's and the observer's."""
    scenario = paper if scheme == "characteristics" else paper.edits({"numerics.scheme": "upwind", "numerics.dt": 1e-5})
    substeps_agree(k, scenario, X, X_hat, z, theta_hat, kk, t)


def substeps_agree(k, scenario, X, X_hat, z, theta_hat, kk, t):
    """One plant substep and one observer substep of ``scenario`` from the state X, X̂, z
    (ẑ = z / 2), θ̂ at time t, on both engines: the same end point."""
    sim = Simulation(scenario.problem(), engine="numpy")
    kk = min(kk, sim.kmax)
    sim.n = int(round(t / sim.h))
    sim.X, sim.X_hat = np.array([X]), np.array([X_hat])
    sim.z, sim.z_hat = sim.T.init(np.array([z])), sim.T_hat.init(np.array([z]) * 0.5)
    sim.est.theta_hat = np.array([theta_hat])
    st_, start = sim.record()  # the start point at t (Simulation._begin), packed
    sens, par = sim.sensor.record(), compiled.params(sim)
    sp, log = compiled.inputs(sim.problem)
    h, hk = sim.h, sim.h / kk
    t1 = sim.n * h + hk
    nX, nz, nU = st_.X.shape[1], st_.z.shape[1], start.U.shape[1]
    ws = k.scratch(nX, nz, nU, st_.z.shape[2], st_.z_hat.shape[2])
    k.inputs(sp, log, 0, t1, ws.U1, ws.U1_rate)
    level = int(round(math.log2(kk)))
    Z1 = k._plant_substep(
        0,
        kk,
        level,
        h,
        hk,
        t1,
        st_,
        start,
        sens,
        par.A1,
        par.A2,
        par.G1,
        par.G2,
        par.form,
        par.rho,
        par.matrices,
        par.T,
        ws,
    )
    U1, U1_rate = sim.problem.inputs(t1)
    close(ws.U1, U1[0])
    X1, z1, p1, m1 = sim._plant_substep(kk, hk, t1, U1, U1_rate)
    close(ws.X1, X1[0])
    close(ws.z1, z1[0])
    close(ws.f1, p1["f"][0])
    if p1["rest"] is not None:
        close(ws.rest, p1["rest"][0])
    for name in ("Y1", "Y2", "u"):
        close(getattr(ws, f"{name}m" if name != "u" else "u1"), m1[name][0], 1e-11)
    close(Z1, m1["Z1"][0, 0])
    if sim.T.order == 2:
        close(st_.err, sim._err)
    fail = k._observer_substep(
        0,
        kk,
        level,
        h,
        hk,
        t1,
        Z1,
        False,
        st_,
        start,
        par.G1,
        par.G2,
        par.L1,
        par.rho,
        par.psi,
        par.Gamma,
        par.vartheta,
        par.matrices,
        par.T_hat,
        par.pose_body,
        par.has_pose,
        par.form.rest,
        par.form.h1,
        ws,
    )
    sim._observer_substep(kk, hk, t1, U1, X1, z1, p1, m1)
    assert fail == -1.0 and sim.status == "running"
    close(st_.theta_hat, sim.est.theta_hat, 1e-10)
    close(st_.X_hat, sim.X_hat, 1e-10)
    close(st_.z_hat, sim.z_hat, 1e-10)
    close(st_.X, sim.X)
    obs = sim._start["obs"]
    close(start.K1z_hat, obs["K1z_hat"], 1e-10)
    close(start.g_rest, obs["g_rest"], 1e-10)
    if obs["rest"] is not None:
        close(start.rest_hat, obs["rest"], 1e-10)


@SETTINGS
@given(
    body=st.lists(real, min_size=9, max_size=9),
    X=st.lists(real, min_size=2, max_size=2),
    psi=st.floats(-7.0, 7.0, allow_nan=False),
)
def test_pose_rate_is_planar_pose(k, body, X, psi):
    """The display pose of a body whose velocities are affine in X, both engines."""
    from rollobs_app.core.system import planar_pose

    B = np.array(body).reshape(3, 3)
    P = np.array([psi, 0.3, -0.2])
    out = np.empty(3)
    k.pose_rate(B, np.array(X), P, out)
    close(out, planar_pose(B)(np.array(X), P))
