"""The LuGre quarter car (docs/model.md, "5c. The LuGre quarter car"): its class terms are
the substitution of the PDE into the LuGre force, integrated by parts; its runs converge,
at the scheme's order 2, to a direct simulation of the unsubstituted form (F with ∂z/∂t
computed from z); it runs on both engines alike (K3 and h1 compiled), and through `run`, `--rrd`/`replay`, `sweep`,
`estimate` and `figures`; its three bundled scenarios teach what their comments say."""

from __future__ import annotations

import csv
import dataclasses
import math

import numpy as np
import pytest
from helpers import ROOT, rollobs
from test_compiled import PARITY, both, worst  # the engines' parity, as for every model

from rollobs_app import scenario as sc
from rollobs_app.core.driver import simulate
from rollobs_app.errors import ScenarioError
from rollobs_app.models import MODELS
from rollobs_app.models.lugre.model import Wheel, lugre_system, params, pressure, stribeck

SCEN = ROOT / "scenarios"
TRACTION, BRAKING, SINE = (SCEN / f"lugre_{n}.toml" for n in ("traction", "gentle_braking", "slip_sine"))
KINDS = [Wheel(), Wheel(pressure="exponential", decay=1.5)]


def write(tmp_path, path, **changes):
    """The bundled scenario at ``path`` with ``changes``, as a file in tmp_path."""
    out = tmp_path / path.name
    out.write_text(sc.load(path).edits(changes).dumps(), encoding="utf-8")
    return out


def rows(path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


# --- the class terms ------------------------------------------------------------------
@pytest.mark.unit
@pytest.mark.parametrize("w", KINDS, ids=["uniform", "exponential"])
def test_the_class_terms_are_the_issue_s(w):
    """K1 = Fn(σ0 f + σ1 λ f′), K2 = −Fn σ1 λ f(1), K3 = Fn σ1 f, h1 = Fn(σ1 ∫f + σ2) v,
    A1 = −c/m, G1 = 1/m, A2 = −1, G2 = 1, Σ(v) = −σ0|v|/g(v), h2 = identity."""
    s = lugre_system([w])
    lam = w.V0 / w.L
    xi = np.linspace(0.0, 1.0, 11)
    a = w.decay if w.pressure == "exponential" else 0.0
    f = np.ones_like(xi) if a == 0 else a * np.exp(-a * xi) / (1 - np.exp(-a))
    df = -a * f
    np.testing.assert_allclose(s.K1(xi)[0, :, 0, 0], w.Fn * (w.sigma0 * f + w.sigma1 * lam * df), rtol=1e-14)
    np.testing.assert_allclose(s.K3(xi)[0, :, 0, 0], w.Fn * w.sigma1 * f, rtol=1e-14)
    np.testing.assert_allclose(s.K2[0, 0, 0], -w.Fn * w.sigma1 * lam * f[-1], rtol=1e-14)
    fine = np.linspace(0.0, 1.0, 20001)
    assert np.trapezoid(pressure(np.array(a), fine)[0], fine) == pytest.approx(1.0, rel=1e-8)  # normalised
    v = np.array([[0.37]])
    np.testing.assert_allclose(s.h1(v), w.Fn * (w.sigma1 + w.sigma2) * v, rtol=1e-14)
    g = w.mu_c + (w.mu_s - w.mu_c) * np.exp(-((0.37 / w.v_s) ** w.alpha))
    np.testing.assert_allclose(s.Sigma(v), -w.sigma0 * 0.37 / g, rtol=1e-14)
    assert (s.A1[0, 0, 0], s.G1[0, 0, 0], s.A2[0, 0, 0], s.G2[0, 0, 0]) == (-w.c / w.m, 1 / w.m, -1.0, 1.0)
    assert s.h2(v) is v
    np.testing.assert_allclose(s.compiled.h1 * v, s.h1(v), rtol=1e-14)  # the compiled form's h1
    np.testing.assert_allclose(s.compiled.sigma(v), s.Sigma(v), rtol=1e-14)  # and Σ, α included


@pytest.mark.unit
@pytest.mark.parametrize("w", KINDS, ids=["uniform", "exponential"])
def test_the_substituted_force_is_the_lugre_force(w):
    """For any profile with z(0) = 0: Fn ∫(σ0 z + σ1 ∂z/∂t) f + Fn σ2 v, with ∂z/∂t from the
    PDE and ∂z/∂ξ from z, equals 𝒦1[z] + θ Σ(v) 𝒦2[z] + h1(v): the integration by parts."""
    s, p = lugre_system([w]), {k: float(x[0, 0]) for k, x in params([w]).items()}
    xi = np.linspace(0.0, 1.0, 200001)
    z = 0.01 * np.sin(2.3 * xi) * np.exp(0.7 * xi)  # z(0) = 0, z(1) ≠ 0
    dz = 0.01 * np.exp(0.7 * xi) * (2.3 * np.cos(2.3 * xi) + 0.7 * np.sin(2.3 * xi))
    theta, v = 1.4, np.array([[-0.8]])
    Sig = float(s.Sigma(v)[0, 0])
    dzdt = -p["lam"] * dz + theta * Sig * z + v[0, 0]
    f, _ = pressure(np.array(p["a"]), xi)
    direct = w.Fn * (np.trapezoid((w.sigma0 * z + w.sigma1 * dzdt) * f, xi) + w.sigma2 * v[0, 0])
    K1z = np.trapezoid(s.K1(xi)[0, :, 0, 0] * z, xi) + s.K2[0, 0, 0] * z[-1]
    K2z = np.trapezoid(s.K3(xi)[0, :, 0, 0] * z, xi)
    assert K1z + theta * Sig * K2z + float(s.h1(v)[0, 0]) == pytest.approx(direct, rel=1e-9)
    assert abs(s.K2[0, 0, 0] * z[-1]) > 0.1 * abs(direct)  # the boundary term is a sizeable part of F


# --- against a direct simulation of the unsubstituted form ----------------------------
def direct(w: Wheel, theta: float, V0: float, A: float, om: float, T: float, N: int):
    """(t, V, F) of the quarter car in its unsubstituted form: F = Fn ∫(σ0 z + σ1 ∂z/∂t) f dξ
    + Fn σ2 v with ∂z/∂t taken from z itself, the second-order backward difference in time
    at fixed ξ, and no K2, K3 or h1. The patch is carried on ξ_k = k/N (step 1/(λN), one
    node a step, so every value stays on a node), each bristle by Heun's rule along its
    characteristic; V by Heun's rule; the integral by Simpson's rule. U = V0 + A(1 − cos ωt)."""
    p = {k: float(x[0, 0]) for k, x in params([w]).items()}
    d = 1.0 / (p["lam"] * N)
    xi = np.arange(N + 1) / N
    f, _ = pressure(np.array(p["a"]), xi)
    simpson = np.where(np.arange(N + 1) % 2 == 1, 4.0, 2.0)
    simpson[[0, -1]] = 1.0
    simpson *= 1.0 / (3 * N)

    def U(t):
        return V0 + A * (1 - math.cos(om * t))

    def a_of(v):
        return -theta * p["sigma0"] * abs(v) / float(stribeck(p, v))

    def F_of(z, z1, z2, v):
        dzdt = (3 * z - 4 * z1 + z2) / (2 * d)
        return p["Fn"] * (simpson @ ((p["sigma0"] * z + p["sigma1"] * dzdt) * f) + p["sigma2"] * v)

    def rate(V, F):
        return (-p["c"] * V + F) / p["m"]

    V, z = V0, np.zeros(N + 1)
    z1, z2 = z.copy(), z.copy()  # at rest before t = 0 (v(0) = 0)
    F = F_of(z, z1, z2, 0.0)
    n_end = round(T / d)
    out = [(0.0, V, F)]
    for n in range(n_end):
        t = n * d
        v0, r0 = U(t) - V, rate(V, F)
        Vp = V + d * r0
        v1 = U(t + d) - Vp
        k1 = a_of(v0) * z[:-1] + v0
        k2 = a_of(v1) * (z[:-1] + d * k1) + v1
        new = np.concatenate([[0.0], z[:-1] + 0.5 * d * (k1 + k2)])
        V = V + 0.5 * d * (r0 + rate(Vp, F_of(new, z, z1, v1)))
        F = F_of(new, z, z1, U(t + d) - V)
        z2, z1, z = z1, z, new
        out.append(((n + 1) * d, V, F))
    return np.array(out).T


@pytest.mark.integration  # a convergence study: whole runs at three resolutions
@pytest.mark.parametrize("w", KINDS, ids=["uniform", "exponential"])
def test_order_two_against_the_unsubstituted_form(w):
    """V and F of rollobs (K1, K2, K3, h1; characteristics, substeps off) converge to the
    direct simulation at order 2 (measured: slopes 2.00–2.02)."""
    V0, A, om, T, theta = 20.0, 1.0, 2 * np.pi, 0.4, 1.0  # v > 0 throughout: no kink of |v|
    t, V, F = direct(w, theta, V0, A, om, T, 1000)
    _, V_half, F_half = direct(w, theta, V0, A, om, T, 500)
    out = np.arange(0.0, T + 1e-9, 0.004)
    ref = np.interp(out, t, V), np.interp(out, t, F)
    ref_err = np.abs(np.interp(out, t[::2], F_half) - ref[1]).max()  # the reference's own error, bounded above
    base = sc.default("lugre").edits(
        {
            **{f"wheel.{f.name}": getattr(w, f.name) for f in dataclasses.fields(w)},
            "run.duration": T,
            "run.output_rate": 250.0,
            "initial.X": [V0],
            "initial.z": [0.0],
            "friction.theta_1": [[0.0, theta]],
            "steering.wheel.offset": V0 + A,
            "steering.wheel.amplitude": [A],
            "steering.wheel.omega": [om],
            "steering.wheel.phase": [-np.pi / 2],
        }
    )
    errs = []
    for dt in (2e-3, 1e-3, 5e-4):
        s = base.edit("numerics.dt", dt)
        tr = simulate(dataclasses.replace(s.problem(), substep_tol=math.inf), T, output_every=s.output_every)
        assert tr.Y1[1:].min() > 0  # the slip stays positive
        errs.append((np.abs(tr.X[:, 0] - ref[0]).max(), np.abs(tr.K1z[:, 0] - ref[1]).max()))
    e = np.array(errs)
    slopes = np.log2(e[:-1] / e[1:])
    assert np.all((1.9 < slopes) & (slopes < 2.15)), (slopes, e)
    assert ref_err < 0.05 * e[-1, 1], (ref_err, e)  # the reference is far finer than the finest run
    assert e[-1, 1] < 1e-4 * np.abs(ref[1]).max() and e[-1, 0] < 1e-6 * V0, e


@pytest.mark.integration  # a convergence study
def test_the_upwind_scheme_converges_to_the_same_run_at_order_one():
    """The paper's discretisation (explicit Euler, upwind in ξ, at a fixed CFL number) runs
    the wheel too, K2, K3 and h1 included, and its V, F and θ̂ approach the default
    scheme's at order 1 (measured: halving Δξ and Δt halves the errors, 2.0×)."""
    s = sc.load(SINE).edits({"run.duration": 0.5})
    ref = sc.simulate_scenario(s).series()
    errs = []
    for dxi, dt in ((0.02, 2e-4), (0.01, 1e-4)):
        up = sc.simulate_scenario(s.edits({"numerics.scheme": "upwind", "numerics.dxi": dxi, "numerics.dt": dt}))
        errs.append([np.abs(up.series()[k] - ref[k]).max() for k in ("V", "F", "theta_hat_1")])
    ratio = np.array(errs[0]) / np.array(errs[1])
    assert np.all((1.8 < ratio) & (ratio < 2.2)), (ratio, errs)


# --- the engine -----------------------------------------------------------------------
def short_run(path, scheme: str):
    """The bundled scenario at ``path`` for 0.6 s, θ stepping by 0.6 at 0.3 s, on ``scheme``."""
    s = sc.load(path)
    theta = s.friction.theta_1[0][1]
    edits = {"run.duration": 0.6, "friction.theta_1": [[0.0, theta], [0.3, theta + 0.6]]}
    if scheme == "upwind":  # CFL λ·dt/dxi = 80 · 2e-4 / 0.02 = 0.8
        edits.update({"numerics.scheme": "upwind", "numerics.dt": 2e-4, "numerics.dxi": 0.02})
    return s.edits(edits)


@pytest.mark.unit
@pytest.mark.parametrize("scheme", ["characteristics", "upwind"])
@pytest.mark.parametrize("path", [TRACTION, BRAKING, SINE], ids=["traction", "braking", "sine"])
def test_it_runs_compiled_and_every_series_is_numpys(path, scheme):
    """`numerics.engine = "auto"` runs the wheel compiled (K3, h1 and α in the compiled
    form), and every exported series and both profiles equal the NumPy engine's to 1e-10
    of their size, across a jump of θ."""
    s = short_run(path, scheme)
    assert s.problem().not_compiled() is None
    runs = both(s)
    assert runs["numpy"].status == runs["numba"].status == "finished"
    d, name = worst(runs["numpy"], runs["numba"])
    assert d <= PARITY, f"{name} differs by {d:.3g} of its size"


@pytest.mark.unit
def test_a_switch_of_engine_mid_run_carries_the_rest_of_the_drive():
    """numba → numpy → numba at step boundaries, with noise, gives the run of NumPy alone:
    the start point's rest of the drive (Θ Σ 𝒦2 + h1, the plant's and the observer's) goes
    back and forth with the state."""
    from rollobs_app.core.simulation import Simulation

    p = short_run(SINE, "characteristics").edits({"sensors.noise_Y1": [0.002]}).problem()
    sim = Simulation(p, engine="numba")
    for engine, steps in (("numba", 137), ("numpy", 151), ("numba", 312)):
        sim.use_engine(engine)
        assert sim.advance(steps, 10)[0]
    alone = Simulation(p, engine="numpy")
    alone.step(600)
    a, b = sim.raw(), alone.raw()
    for key in ("X", "X_hat", "theta_hat", "K1z", "K1z_hat", "Y1", "Y2", "z_state", "z_hat_state", "pe_gram"):
        assert np.max(np.abs(a[key] - b[key])) <= PARITY * np.max(np.abs(b[key])), key


@pytest.mark.unit
def test_the_model_is_registered_with_its_tables():
    m = MODELS["lugre"]
    assert (m.section, m.sizes, m.inputs.names()) == ("wheel", (1, 1, 1), ("wheel",))
    s = sc.load(SINE)
    assert s.plant.pressure == "exponential" and sc.loads(s.dumps()) == s
    with pytest.raises(ScenarioError, match="wheel.sigma0: must be > 0"):
        s.edit("wheel.sigma0", -1.0)
    with pytest.raises(ScenarioError, match="wheel.pressure"):
        s.edit("wheel.pressure", "parabolic")


# --- the bundled scenarios through the command line -----------------------------------
@pytest.mark.integration
def test_traction_runs_exports_records_replays_and_draws(tmp_path):
    """The road turns wet (θ 1 → 1.8) at 1.5 s here: θ̂ follows it; the export is a log
    whose estimate round-trips θ̂ to 1e-4; the recording replays the run's numbers."""
    scen = write(tmp_path, TRACTION, **{"run.duration": 3.0, "friction.theta_1": [[0.0, 1.0], [1.5, 1.8]]})
    out, rrd, again = tmp_path / "run.csv", tmp_path / "run.rrd", tmp_path / "again.csv"
    r = rollobs("run", scen, "--export", out, "--rrd", rrd, "--quiet")
    assert r.returncode == 0, r.stderr
    assert "phase from t = 0.000 s, θ = [1.0000]: converged 1.201 s after the start (t = 1.201 s" in r.stdout, r.stdout
    assert "phase from t = 1.500 s, θ = [1.8000]: converged 0.627 s after the change (t = 2.127 s" in r.stdout, r.stdout
    table = rows(out)
    assert list(table[0]) == [
        "t", "V", "V_hat", "U", "dU", "theta_1", "theta_hat_1", "F", "F_hat", "Y1", "Y2",
        "norm_true", "norm_hat", "norm_err", "pe_level", "lyapunov_V",
    ]  # fmt: skip
    assert len(table) == 3001
    last = table[-1]
    assert float(last["theta_hat_1"]) == pytest.approx(1.8, rel=1e-3)
    # Y1 = v = U − V, to the export's 10 significant digits
    assert float(last["Y1"]) == pytest.approx(float(last["U"]) - float(last["V"]), abs=1.1e-8)

    r = rollobs("replay", rrd, "--export", again)
    assert r.returncode == 0, r.stderr
    rec, run = np.loadtxt(again, delimiter=",", skiprows=1), np.loadtxt(out, delimiter=",", skiprows=1)
    idx = np.searchsorted(run[:, 0], rec[:, 0] - 1e-12)
    np.testing.assert_array_equal(rec, run[idx])
    r = rollobs("replay", rrd, "--summary")
    assert r.returncode == 0 and "0.627 s after the change (t = 2.127 s" in r.stdout, r.stdout + r.stderr

    est = tmp_path / "est.csv"
    r = rollobs("estimate", out, "--scenario", scen, "--export", est, "--window", "0.5")  # settled from 2.13 s
    assert r.returncode == 0, r.stdout + r.stderr
    assert "status: ok" in r.stdout
    assert float(rows(est)[-1]["theta_hat_1"]) == pytest.approx(float(last["theta_hat_1"]), rel=1e-4)

    figs = tmp_path / "figs"
    r = rollobs("figures", rrd, "--out", figs, "--formats", "png", "--profile-times", "0.01,1,2")
    assert r.returncode == 0, r.stderr
    drawn = sorted(p.name for p in figs.iterdir())
    assert drawn and all(name.endswith(".png") for name in drawn), drawn
    assert all((figs / name).stat().st_size > 1000 for name in drawn)


@pytest.mark.integration
def test_gentle_braking_loses_pe_and_the_estimate_says_so(tmp_path):
    scen = write(tmp_path, BRAKING, **{"run.duration": 3.0})
    out = tmp_path / "run.csv"
    r = rollobs("run", scen, "--export", out, "--quiet")
    assert "not converged" in r.stdout, r.stdout
    table = rows(out)
    pe = np.array([float(row["pe_level"]) for row in table if float(row["t"]) >= 1.0])
    slip = np.array([abs(float(row["Y1"])) for row in table])
    assert np.median(pe) < 1e-4 and slip.max() < 0.06, (np.median(pe), slip.max())
    assert abs(float(table[-1]["theta_hat_1"]) - 1.0) > 0.5  # θ̂ is far from θ = 1
    r = rollobs("estimate", out, "--scenario", scen)
    assert r.returncode == 1 and "status: not identifiable" in r.stdout, r.stdout + r.stderr
    assert "the input does not excite the tyres enough" in r.stdout  # U = ωR: no steering here


@pytest.mark.integration
def test_the_slip_sine_identifies_theta(tmp_path):
    scen = write(tmp_path, SINE, **{"run.duration": 2.0})
    out = tmp_path / "run.csv"
    r = rollobs("run", scen, "--export", out, "--quiet")
    assert r.returncode == 0, r.stderr
    assert "phase from t = 0.000 s, θ = [1.3000]: converged 1.224 s after the start (t = 1.224 s" in r.stdout, r.stdout
    table = rows(out)
    assert float(table[-1]["theta_hat_1"]) == pytest.approx(1.3, rel=1e-3)
    slip = [float(row["Y1"]) for row in table]
    assert min(slip) < -0.3 and max(slip) > 0.3  # the slip changes sign


@pytest.mark.integration
def test_the_wheel_sweeps_and_the_larger_gain_converges_sooner(tmp_path):
    scen = write(tmp_path, SINE, **{"run.duration": 3.0})
    out = tmp_path / "sweep.csv"
    r = rollobs("sweep", scen, "--vary", "observer.Gamma=1000:4000:log:2", "--export", out)
    assert r.returncode == 0, r.stderr
    table = rows(out)
    assert [float(row["observer.Gamma"]) for row in table] == [1000.0, 4000.0]
    assert all(row["status"] == "finished" for row in table)
    assert float(table[1]["t_conv_since_change_1"]) < float(table[0]["t_conv_since_change_1"])


@pytest.mark.integration
def test_estimate_on_several_logs_of_the_one_patch_model(tmp_path):
    """`estimate LOGS… --summary` prints one line per log with the model's one θ̂."""
    scen = write(tmp_path, SINE, **{"run.duration": 1.5})
    out = tmp_path / "run.csv"
    assert rollobs("run", scen, "--export", out, "--quiet").returncode == 0
    copy = tmp_path / "copy.csv"
    copy.write_bytes(out.read_bytes())
    table = tmp_path / "logs.csv"
    r = rollobs("estimate", out, copy, "--scenario", scen, "--summary", table, "--window", "0.2")
    assert r.stderr.count("error") == 0, r.stderr
    lines = [line for line in r.stdout.splitlines() if "final θ̂" in line]
    assert len(lines) == 2, r.stdout
    for line in lines:  # one value, the one patch's θ̂ (1.3 after 1.5 s of slip sine)
        assert float(line.split("final θ̂ = [")[1].removesuffix("]")) == pytest.approx(1.3, rel=1e-3), line
    assert [row["theta_hat_1"] for row in rows(table)] == [rows(table)[0]["theta_hat_1"]] * 2


@pytest.mark.integration
def test_the_wheel_sweeps_on_dask_as_here(tmp_path):
    """`sweep --dask local` gives the bytes of the local sweep (each task a NumPy run)."""
    pytest.importorskip("distributed", reason="the dask extra is not installed (pip install 'rollobs[dask]')")
    scen = write(tmp_path, TRACTION, **{"run.duration": 0.5})
    args = ("sweep", scen, "--vary", "wheel.sigma0=30:50:lin:2", "--batch-size", "1", "--quiet", "--export")
    r = rollobs(*args, tmp_path / "local.csv")
    assert r.returncode == 0, r.stderr
    r = rollobs(*args, tmp_path / "dask.csv", "--dask", "local")
    assert r.returncode == 0, r.stderr
    local = (tmp_path / "local.csv").read_bytes()
    assert local == (tmp_path / "dask.csv").read_bytes() and len(local.splitlines()) == 1 + 2


@pytest.mark.integration
def test_a_recording_of_the_wheel_runs_again_to_the_same_numbers(tmp_path):
    """`run --from FILE.rrd`: the stored scenario (model, wheel, U(t)) gives the run again."""
    scen = write(tmp_path, SINE, **{"run.duration": 0.5})
    first, again, rrd = tmp_path / "first.csv", tmp_path / "again.csv", tmp_path / "run.rrd"
    assert rollobs("run", scen, "--export", first, "--rrd", rrd, "--quiet").returncode == 0
    r = rollobs("run", "--from", rrd, "--export", again, "--quiet")
    assert r.returncode == 0, r.stderr
    assert first.read_bytes() == again.read_bytes()
