"""The compiled engine (numba) against the NumPy engine, its reference: every series of
every bundled scenario on both schemes, random valid scenarios, events and retunes,
batches, a switch of engine mid-run; the engine choice and its one-line refusals; and
numba's on-disk cache where the package folder is read-only."""

import dataclasses
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest
from helpers import rollobs, scenario_file, short, wait_for
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from rollobs_app import scenario as sc
from rollobs_app.core import compiled
from rollobs_app.core.problem import Event
from rollobs_app.core.simulation import Simulation
from rollobs_app.core.system import CompiledForm, System
from rollobs_app.errors import InvalidField, ScenarioError, SystemDataError
from rollobs_app.models.vehicle.model import Vehicle, vehicle_system

PARITY = 1e-10  # max |numba − numpy| of a series, relative to the series' max |value|
ROOT = Path(__file__).resolve().parents[1]


def both(scenario, events=()):
    """The Trajectory of ``scenario`` on each engine."""
    return {
        engine: sc.simulate_scenario(scenario.edits({"numerics.engine": engine}), events=events)
        for engine in ("numpy", "numba")
    }


def worst(a, b) -> tuple[float, str]:
    """The largest relative difference over every series and both profiles, and where."""
    out = (0.0, "")
    sa, sb = a.series(), b.series()
    sa.update(z=a.z, z_hat=a.z_hat)
    sb.update(z=b.z, z_hat=b.z_hat)
    assert sa.keys() == sb.keys()
    for name in sa:
        scale = np.max(np.abs(sa[name]))
        d = np.max(np.abs(sa[name] - sb[name])) / scale if scale > 0 else np.max(np.abs(sb[name]))
        out = max(out, (float(d), name))
    return out


@pytest.mark.integration  # the whole run on both engines: minutes of NumPy, not the fast loop
@pytest.mark.parametrize("scheme", ["characteristics", "upwind"])
@pytest.mark.parametrize("name", sorted(sc.bundled()))
def test_every_bundled_scenario_matches_numpy(name, scheme):
    s = sc.load(sc.resolve(name))
    assert s.main.problem().not_compiled() is None  # every bundled model runs compiled
    why = sc.observers(s).not_compiled()  # but an observer with a model of its own runs on NumPy
    if why:
        pytest.skip(f"{name}: {why}")
    if scheme == "characteristics":  # past the paper's jump at t = 5 s
        s = s.edits({"run.duration": min(s.run.duration, 6.0)})
    else:  # the paper's discretisation at CFL 0.56: 20 000 steps a second, 10 000 here
        s = s.edits({"run.duration": 0.5, "numerics.scheme": scheme, "numerics.dt": 5e-5, "numerics.dxi": 0.02})
    runs = both(s)
    assert runs["numpy"].status == runs["numba"].status == "finished"
    assert len(runs["numpy"].t) == len(runs["numba"].t)
    d, series = worst(runs["numpy"], runs["numba"])
    assert d <= PARITY, f"{name}, {scheme}: {series} differs by {d:.3g} of its size"


STEERING = st.sampled_from(
    [
        {},
        {
            "steering.front.kind": "lane_change",
            "steering.front.amplitude": [0.03],
            "steering.front.omega": [],
            "steering.front.phase": [],
            "steering.front.start": 0.05,
            "steering.front.durations": [0.2, 0.05, 0.2],
        },
        {
            "steering.front.kind": "chirp",
            "steering.front.amplitude": [0.02],
            "steering.front.omega": [],
            "steering.front.phase": [],
            "steering.front.f0": 0.5,
            "steering.front.f1": 4.0,
            "steering.front.sweep_time": 0.3,
            "steering.front.sweep": "log",
        },
        {
            "steering.rear.kind": "table",
            "steering.rear.points": [[0.0, 0.0], [0.1, 0.02], [0.3, -0.01]],
            "steering.rear.amplitude": [],
            "steering.rear.omega": [],
            "steering.rear.phase": [],
        },
    ]
)


@pytest.mark.integration  # the whole run on both engines: minutes of NumPy, not the fast loop
@settings(
    max_examples=10,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
    phases=[Phase.explicit, Phase.reuse, Phase.generate],
    derandomize=not os.environ.get("HYPOTHESIS_RANDOM"),
)
@given(
    gamma=st.floats(1.0, 1e4),
    rho=st.floats(1.0, 200.0),
    psi=st.floats(1.0, 200.0),
    q=st.floats(1.0, 100.0),
    theta=st.tuples(st.floats(0.3, 3.0), st.floats(0.3, 3.0)),
    jump=st.floats(0.05, 0.35),
    ratio=st.floats(0.8, 1.2),
    noise=st.floats(0.0, 0.05),
    rate=st.sampled_from([0.0, 0.0, 250.0]),
    stribeck=st.booleans(),
    scheme=st.sampled_from(["characteristics", "upwind"]),
    steering=STEERING,
    seed=st.integers(0, 2**31),
)
def test_random_scenarios_match_numpy(
    gamma, rho, psi, q, theta, jump, ratio, noise, rate, stribeck, scheme, steering, seed
):
    edits = {
        "observer.Gamma": [gamma, gamma],
        "observer.rho": rho,
        "observer.psi": psi,
        "observer.q": q,
        "friction.theta_1": [[0.0, theta[0]], [jump, theta[1]]],
        "observer.vx_hat_ratio": ratio,
        "sensors.noise_Y1": [noise, noise],
        "sensors.noise_Y2": [10 * noise, 10 * noise],
        "sensors.sample_rate": rate,
        "numerics.scheme": scheme,
        "run.duration": 0.4,
        "run.seed": seed,
        **steering,
    }
    if scheme == "upwind":  # its CFL limit: λ̂·dt/dxi = 222 · 1.2 · 5e-5 / 0.02 ≤ 0.67
        edits.update({"numerics.dt": 5e-5, "numerics.dxi": 0.02})
    if stribeck:
        edits["vehicle.mu.kind"] = "stribeck"
    runs = both(sc.Scenario().edits(edits))
    d, series = worst(runs["numpy"], runs["numba"])
    assert d <= PARITY, f"{series} differs by {d:.3g} of its size"


@pytest.mark.unit
def test_events_and_retunes_match_numpy():
    """Timed edits (gains, friction, steering, noise, speed ratio) retune the run mid-way;
    the steering edits ramp (a second one, and a gain edit, inside the first's ramp)."""
    s = sc.load(sc.resolve("paper_mu_split")).edits({"run.duration": 1.5, "sensors.noise_Y1": [0.005, 0.005]})
    events = [
        Event(0.3, 300, "observer.Gamma", [50.0, 50.0]),
        Event(0.5, 500, "friction.theta_2", [[0.0, 0.9]]),
        Event(0.8, 800, "steering.front.offset", 0.01),
        Event(0.85, 850, "observer.psi", 2.0),
        Event(0.9, 900, "steering.front.amplitude", [0.03, 0.01]),
        Event(1.0, 1000, "observer.vx_hat_ratio", 1.1),
        Event(1.2, 1200, "sensors.noise_Y2", [0.5, 0.5]),
    ]
    runs = both(s, events)
    d, series = worst(runs["numpy"], runs["numba"])
    assert d <= PARITY, f"{series} differs by {d:.3g} of its size"


@pytest.mark.integration  # the whole run on both engines: minutes of NumPy, not the fast loop
@pytest.mark.parametrize("scheme", ["characteristics", "upwind"])
def test_a_measured_log_runs_on_the_compiled_engine_as_on_numpy(scheme):
    """The observer on a log (no plant: the log's δ, Y1, Y2 read between samples), with an
    observer variant beside it: every series, the variant's and the predicted Ŷ1, Ŷ2
    included, and ẑ agree; no truth series on either engine."""
    from rollobs_app.io.logs import read_log

    log = read_log(Path(__file__).parent / "data" / "synthetic_log.csv").measured
    s = sc.load(sc.resolve("paper_mu_split")).edits(
        {
            "numerics.scheme": scheme,
            "numerics.dt": 5e-4 if scheme == "characteristics" else 5e-5,
            "observer.variant": [{"name": "Γ ×10", "Gamma": [5e4, 5e4]}],
        }
    )
    runs = {e: sc.estimate_log(s.edits({"numerics.engine": e}), log) for e in ("numpy", "numba")}
    a, b = runs["numpy"].series(), runs["numba"].series()
    assert a.keys() == b.keys() and "Y1_hat_1" in a and "theta_hat_1__Γ_10" in a and "theta_1" not in a
    for name in a:
        assert np.max(np.abs(a[name] - b[name])) <= PARITY * np.max(np.abs(a[name])), name
    zh = runs["numpy"].z_hat
    assert np.max(np.abs(zh - runs["numba"].z_hat)) <= PARITY * np.max(np.abs(zh))


@pytest.mark.unit
def test_switching_engine_mid_run_carries_the_state_exactly():
    """numba → numpy → numba at step boundaries gives the run of either engine alone."""
    p = sc.load(sc.resolve("noisy_sensors")).edits({"run.duration": 1.0}).problem()
    sim = Simulation(p, engine="numba")
    every = 10
    parts = []
    for engine, steps in (("numba", 237), ("numpy", 151), ("numba", 612)):
        sim.use_engine(engine)
        assert sim.engine == engine
        ok, samples = sim.advance(steps, every)
        assert ok
        parts.append(samples["theta_hat"] if "theta_hat" in samples else None)
    alone = Simulation(p, engine="numpy")
    alone.step(1000)
    a, b = sim.raw(), alone.raw()
    for key in ("X", "X_hat", "theta_hat", "Y1", "Y2", "z_state", "z_hat_state", "pe_gram"):
        scale = np.max(np.abs(b[key]))
        assert np.max(np.abs(a[key] - b[key])) <= PARITY * scale, key


@pytest.mark.unit
def test_batch_members_equal_their_single_runs():
    base = sc.load(sc.resolve("paper_mu_split")).edits({"run.duration": 1.0, "sensors.noise_Y1": [0.01, 0.01]})
    variations = [
        {"observer.Gamma": [g, g], "run.seed": i, "observer.vx_hat_ratio": r}
        for i, (g, r) in enumerate([(1.0, 1.0), (30.0, 0.9), (300.0, 1.1), (1e4, 1.0)])
    ]
    batch = sc.simulate_batch(base, variations)
    for v, member in zip(variations, batch):
        single = sc.simulate_scenario(sc.apply_variation(base, v))
        for key in ("theta_hat", "X_hat", "norm_err", "pe_level", "z_hat"):
            scale = np.max(np.abs(single.data[key]))
            assert np.max(np.abs(member.data[key] - single.data[key])) <= 1e-12 * scale, key
    numpy_batch = sc.simulate_batch(base.edits({"numerics.engine": "numpy"}), variations)
    for a, b in zip(batch, numpy_batch):
        assert worst(a, b)[0] <= PARITY


@pytest.mark.unit
def test_auto_picks_numba_for_the_vehicle_and_numpy_without_a_compiled_form():
    p = sc.Scenario().problem()
    assert p.engine == "auto" and p.not_compiled() is None
    assert Simulation(p).engine == "numba"
    plain = vehicle_system(Vehicle())
    bare = System(
        **{
            f: getattr(plain, f)
            for f in ("A1", "A2", "G1", "G2", "Lambda", "Sigma", "K1", "h2", "h2_inv", "dh2", "pose")
        }
    )
    q = sc.Scenario().problem()
    fields = {f.name: getattr(q, f.name) for f in dataclasses.fields(q)}
    fields.update(
        system=bare,
        X0=np.zeros(2),
        z0=np.zeros(2),
        X_hat0=np.zeros(2),
        z_hat0=np.zeros(2),
        theta_hat0=np.ones(2),
        L1=q.L1[0],
        rho=1.0,
        psi=1.0,
        Gamma=np.eye(2),
        Lambda_hat=None,
        noise_Y1=0.0,
        noise_Y2=0.0,
        P=None,
    )
    from rollobs_app.core.problem import Problem

    assert Simulation(Problem(**fields)).engine == "numpy"
    with pytest.raises(InvalidField, match="engine: 'numba' cannot run this problem: its System has no compiled"):
        Problem(**dict(fields, engine="numba"))


@pytest.mark.unit
def test_engine_key_is_checked_in_one_line(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text('[numerics]\nengine = "fortran"\n')
    with pytest.raises(ScenarioError) as e:
        sc.load(f)
    assert "numerics.engine" in str(e.value) and "\n" not in str(e.value)


@pytest.mark.unit
def test_a_compiled_form_that_disagrees_with_the_callables_is_refused():
    v = vehicle_system(Vehicle())
    wrong = CompiledForm(s=np.array([165.0, 400.0]), mu_c=np.ones(2), mu_s=np.ones(2), v_s=np.ones(2), c=2.0, c_inv=0.5)
    fields = {f: getattr(v, f) for f in ("A1", "A2", "G1", "G2", "Lambda", "Sigma", "K1", "h2", "h2_inv", "dh2")}
    with pytest.raises(SystemDataError, match="compiled form disagrees"):
        System(**fields, compiled=wrong)


@pytest.mark.unit
def test_a_compiled_form_whose_h1_or_stribeck_exponent_is_not_the_systems_is_refused():
    """The LuGre wheel's form with its h1 coefficient or its α changed, or without its h1."""
    from rollobs_app.models.lugre.model import Wheel, lugre_system

    s = lugre_system([Wheel()])
    fields = {f: getattr(s, f) for f in ("A1", "A2", "G1", "G2", "Lambda", "Sigma", "K1", "K2", "K3", "h1")}
    form = s.compiled
    assert System(**fields, compiled=form).compiled is form
    for wrong in (dict(h1=form.h1 * 1.01), dict(alpha=form.alpha * 1.01)):
        with pytest.raises(SystemDataError, match="compiled form disagrees with Sigma, h1"):
            System(**fields, compiled=dataclasses.replace(form, **wrong))
    with pytest.raises(SystemDataError, match="has an h1 coefficient exactly when the System has an h1"):
        System(**fields, compiled=dataclasses.replace(form, h1=None))


class ReadOnlyCopy:
    """A copy of the package in a folder nobody can write to (a wheel in a system
    site-packages), and its first ``rollobs run`` under way in the background: a
    numba compile of a minute or two, which conftest starts as the file's first test starts so
    that it runs beside the other tests. As root, whom permissions do not stop, the
    folders are made immutable (chattr +i)."""

    def __init__(self) -> None:
        self.root = Path(tempfile.mkdtemp(prefix="rollobs-read-only-"))
        self.package, self.home = self.root / "site" / "rollobs_app", self.root / "home"
        self.skip, self.first = None, None
        shutil.copytree(ROOT / "rollobs_app", self.package, ignore=shutil.ignore_patterns("__pycache__"))
        shutil.copytree(ROOT / "scenarios", self.package / "scenarios")
        self.home.mkdir()
        if os.geteuid() == 0:
            if subprocess.run(["chattr", "-R", "+i", str(self.package)], capture_output=True).returncode != 0:
                self.skip = "root, and chattr +i is not allowed here: no folder is read-only to root"
                return
        else:
            for path in [self.package, *self.package.rglob("*")]:
                os.chmod(path, 0o555 if path.is_dir() else 0o444)
        self.env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_")}
        self.env.update(
            PYTHONPATH=str(self.package.parent), HOME=str(self.home), XDG_CACHE_HOME=str(self.home / ".cache")
        )
        self.cmd = [sys.executable, "-m", "rollobs_app", "run", "paper_mu_split", "--quiet"]
        self.first = subprocess.Popen(
            self.cmd, env=self.env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=self.home
        )

    def run(self) -> subprocess.CompletedProcess:
        return subprocess.run(self.cmd, env=self.env, capture_output=True, text=True, cwd=self.home, timeout=600)

    def cleanup(self) -> None:
        if not self.root.exists():  # cleaned up already
            return
        if self.first is not None and self.first.poll() is None:
            self.first.kill()
            self.first.communicate()
        if os.geteuid() == 0:
            subprocess.run(["chattr", "-R", "-i", str(self.package)], capture_output=True)
        else:
            for path in [self.package, *self.package.rglob("*")]:
                os.chmod(path, 0o755 if path.is_dir() else 0o644)
        shutil.rmtree(self.root, ignore_errors=True)


@pytest.mark.integration
def test_the_cache_works_where_the_package_folder_is_read_only(request):
    """In a read-only copy of the package (``ReadOnlyCopy``) the first ``rollobs run``
    says it compiles, into the user's cache; the second loads it from there."""
    copy = getattr(request.node, "started", None) or ReadOnlyCopy()
    try:
        if copy.skip:
            pytest.skip(copy.skip)
        with pytest.raises(OSError):
            (copy.package / "probe").write_text("x")
        out, err = copy.first.communicate(timeout=600)
        assert copy.first.returncode == 0, err
        assert "rollobs: compiling (first run only)…" in err
        second = copy.run()
        assert second.returncode == 0, second.stderr
        assert "compiling" not in second.stderr
        assert out == second.stdout  # the same summary
        assert not list(copy.package.rglob("*.nbi")), "nothing may be written into the package folder"
        assert list((copy.home / ".cache").rglob("*.nbi")), "numba's user cache holds the kernels"
    finally:
        copy.cleanup()


test_the_cache_works_where_the_package_folder_is_read_only.start_early = ReadOnlyCopy


@pytest.mark.unit
def test_run_output_is_the_same_on_both_engines_through_the_cli(tmp_path):
    outs = {}
    for engine in ("numpy", "numba"):
        f = scenario_file(
            tmp_path, short(0.5, base="paper_mu_split", edits={"numerics.engine": engine}), f"{engine}.toml"
        )
        out = tmp_path / f"{engine}.csv"
        r = rollobs("run", f, "--export", out, "--quiet")
        assert r.returncode == 0, r.stderr
        outs[engine] = np.genfromtxt(out, delimiter=",", names=True)
    a, b = outs["numpy"], outs["numba"]
    for name in a.dtype.names:
        scale = np.max(np.abs(a[name]))
        assert np.max(np.abs(a[name] - b[name])) <= max(PARITY * scale, 1e-9 * scale), name


@pytest.mark.integration
def test_the_dashboard_starts_on_numpy_and_moves_onto_the_compiled_engine(paper, monkeypatch):
    """While the kernels are not ready (the first ``rollobs serve`` ever), the live run
    starts on NumPy; once a child process has them in the cache, it moves over at a step
    boundary, keeping its time and state, and the snapshot says which engine runs."""
    from rollobs_app.dashboard.live import LiveRun

    monkeypatch.setattr(compiled, "is_compiled", lambda batch=False: False)
    with LiveRun(paper, running=True, speed=1.0) as live:
        first = live.latest
        assert first.engine == "numpy"
        assert wait_for(lambda: live.latest.engine == "numba", timeout=300.0)  # a child compiles: minutes, cold
        moved = live.latest
        assert moved.engine == "numba" and moved.status == "running"
        assert wait_for(lambda: live.latest.t > moved.t)  # the same run goes on
        assert live.latest.t > moved.t >= first.t
        assert live.latest.run_id == first.run_id
