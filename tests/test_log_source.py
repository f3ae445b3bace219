"""The observer on a measurement log as the dashboard's live source (docs/logs.md,
"The dashboard on a log"), without a browser: checkpoints, seeks, gain edits from now
or from the log's start, and what the observer predicts the sensors read."""

import dataclasses

import numpy as np
import pytest
from helpers import ROOT, wait_for

from rollobs_app import scenario as sc
from rollobs_app.bench.browser import free_port
from rollobs_app.core import plant as plant_side
from rollobs_app.core.simulation import Simulation
from rollobs_app.dashboard.layout import layout
from rollobs_app.dashboard.live import LiveRun
from rollobs_app.io.logs import LogError, read_log
from rollobs_app.io.rrd import RrdWriter
from rollobs_app.models import DEFAULT, model

LAYOUT = layout(model(DEFAULT))  # the vehicle's ring columns
COL = LAYOUT.col

SAMPLE = ROOT / "tests" / "data" / "synthetic_log.csv"  # 3 s, noisy, at 1 kHz


@pytest.fixture(scope="module")
def paper(compiled_engine):
    """(With the kernels loaded, a live run starts on the compiled engine, without a
    child process to compile them.)"""
    return sc.load(sc.resolve("paper_mu_split"))


@pytest.fixture(scope="module")
def log():
    return read_log(SAMPLE)


def state(sim: Simulation) -> dict:
    """What a step leaves: the states, θ̂, the PE window's Gram matrix (its integral's
    only output), the step count."""
    return dict(
        X=sim.X.copy(),
        X_hat=sim.X_hat.copy(),
        z=sim.z.copy(),
        z_hat=sim.z_hat.copy(),
        theta_hat=sim.est.theta_hat.copy(),
        pe_gram=sim.raw()["pe_gram"].copy(),
        n=sim.n,
    )


def same(a: dict, b: dict) -> bool:
    return all(np.array_equal(a[k], b[k]) for k in a)


@pytest.mark.unit
@pytest.mark.parametrize("noisy", [False, True])
def test_a_restored_checkpoint_steps_on_to_the_bit(paper, noisy):
    """Stepping on from a restored checkpoint gives what stepping on gave when it was
    taken, with sensor noise (the generators' state) and across a retune since."""
    s = paper.edits({"sensors.noise_Y1": [0.01, 0.01], "sensors.noise_Y2": [5.0, 5.0]}) if noisy else paper
    sim = Simulation(on_numpy(s.problem()))
    sim.step(300)
    cp = sim.checkpoint()
    sim.step(700)
    ref = state(sim)
    sim.retune(s.edit("observer.Gamma", [5e4, 5e4]).problem())  # a later edit, undone by the restore
    sim.step(50)
    sim.restore(cp)
    assert sim.n == 300
    sim.step(700)
    assert same(state(sim), ref)
    sim.restore(cp)  # a checkpoint serves twice
    sim.step(700)
    assert same(state(sim), ref)


@pytest.mark.unit
@pytest.mark.parametrize("engine", ["numpy", "numba"])
def test_a_checkpoint_on_a_log_restores_to_the_bit_on_either_engine(paper, log, engine):
    """The dashboard's seeks on a log: a checkpoint (on the compiled engine, its state
    unpacked) restored after a retune steps on to what stepping on gave, to the bit."""
    sim = Simulation(paper.problem().on_log(log.measured), engine=engine)
    assert sim.engine == engine
    sim.step(300)
    cp = sim.checkpoint()
    sim.step(700)
    ref = sim.raw()
    sim.retune(paper.edit("observer.Gamma", [5e4, 5e4]).problem().on_log(log.measured))
    sim.step(50)
    sim.restore(cp)
    assert sim.n == 300 and sim.engine == engine
    sim.step(700)
    got = sim.raw()
    assert got.keys() == ref.keys() and "Y1_hat" in got and "X" not in got
    assert all(np.array_equal(got[k], ref[k]) for k in ref)


def on_numpy(problem):
    return dataclasses.replace(problem, engine="numpy")  # checkpoints are the NumPy engine's


@pytest.mark.unit
def test_the_predicted_measurements_of_an_observer_on_the_truth_are_the_measurements(paper):
    """Ŷ1, Ŷ2 (``Simulation.predicted``) are eq:Y1, eq:Y2 of a plant in the observer's
    state: with X̂ = X, ẑ = z and θ̂ = θ they are the plant's own Y1, Y2."""
    p = on_numpy(paper.problem())
    sim = Simulation(p)
    sim.step(2000)  # 1 s in: the profiles are far from their initial zero
    sim.X_hat, sim.z_hat = sim.X.copy(), sim.z.copy()
    sim.est = type(sim.est)(
        **{**{f: getattr(sim.est, f) for f in sim.est.__dataclass_fields__}, "theta_hat": p.theta.at(sim.t).copy()}
    )
    U, U_rate = p.inputs(sim.t)
    pl = plant_side.plant(p.system, sim.T, sim.X, sim.z, U, p.theta.at(sim.t))
    Y1, Y2, _ = plant_side.exact_measurements(p.system, pl, U_rate, p.theta.at(sim.t))
    Y1_hat, Y2_hat = sim.predicted(U)
    np.testing.assert_allclose(Y1_hat, Y1, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(Y2_hat, Y2, rtol=1e-12, atol=1e-12)


def rows(run: LiveRun) -> np.ndarray:
    return run.request(lambda r: r.ring.last(len(r.ring)).copy())


def played(run: LiveRun) -> None:
    """Step to the log's end (flat out) and wait for the thread."""
    run.step_once(10**9)
    run.request(lambda r: None, timeout=120.0)


@pytest.mark.unit
def test_a_log_runs_the_estimate_commands_observer_to_its_end(paper, log):
    """The live source on a log is ``rollobs estimate``'s observer: the same θ̂ and X̂ at
    every plotted sample, to the bit; no truth; it stops at the log's end."""
    traj = sc.estimate_log(paper, log.measured)
    with LiveRun(paper, running=False, log=log) as run:
        played(run)
        snap = run.snapshot()
        got = rows(run)
    assert snap.mode == "log" and snap.status == "finished" and snap.t == pytest.approx(3.0) and snap.t_end == 3.0
    assert snap.engine == "numba"  # the compiled engine runs logs too (its kernels are warm in the tests)
    every = round(0.01 / paper.numerics.dt) // paper.output_every  # the ring's 100 Hz against the export's 1 kHz
    idx = np.arange(0, len(traj.t), every)
    assert len(got) == len(idx)
    np.testing.assert_array_equal(got[:, COL["t"]], traj.t[idx])
    np.testing.assert_array_equal(got[:, [COL["theta_hat_1"], COL["theta_hat_2"]]], traj.theta_hat[idx])
    np.testing.assert_array_equal(got[:, [COL["vy_hat"], COL["r_hat"]]], traj.X_hat[idx])
    assert np.isnan(got[:, COL["theta_1"]]).all() and np.isnan(got[:, COL["norm_err"]]).all()
    # the innovation: with the sensors' noise (0.01 m/s on Y1), Y1 − Ŷ1 settles at that level
    late = got[got[:, 0] > 1.0]
    innovation = late[:, [COL["Y1_1"], COL["Y1_2"]]] - late[:, [COL["Y1_hat_1"], COL["Y1_hat_2"]]]
    assert 0.005 < np.sqrt(np.mean(innovation**2)) < 0.05


@pytest.mark.unit
def test_a_seek_back_and_on_gives_the_same_run(paper, log):
    with LiveRun(paper, running=False, log=log) as run:
        played(run)
        before = rows(run)
        run.seek(1.234)
        t = run.request(lambda r: (r.seeking, r.sim.t))
        assert t[1] <= 1.234  # back to a checkpoint (one per second of log), then on
        run.request(lambda r: None)
        assert wait_for(lambda: run.request(lambda r: not r.seeking and r.sim.t > 1.23))
        assert run.request(lambda r: r.sim.t) == pytest.approx(1.234, abs=1e-9)
        assert len(rows(run)) == np.searchsorted(before[:, 0], 1.234 + 1e-9)
        played(run)
        np.testing.assert_array_equal(rows(run), before)
        run.seek(2.5)  # ahead, where it has been: from the checkpoint at 2 s, not from 1.234
        assert run.request(lambda r: r.sim.t) == pytest.approx(2.0)
        assert wait_for(lambda: run.request(lambda r: not r.seeking))
        run.seek(0.5)  # back, then straight ahead again (it crashed the thread: the ring could only shrink)
        assert wait_for(lambda: run.request(lambda r: not r.seeking))
        run.seek(2.7)
        assert wait_for(lambda: run.request(lambda r: not r.seeking and r.sim.t > 2.69))
        np.testing.assert_array_equal(rows(run), before[: np.searchsorted(before[:, 0], 2.7 + 1e-9)])
        assert run.alive


@pytest.mark.unit
def test_a_gain_edit_applies_from_now_and_survives_a_seek_back(paper, log):
    """An edit at t = 1.5 from now: before it the run is as it was, after it re-estimated.
    A seek back before it shows the settings of that time (the controls follow), and
    the run on from there re-applies the edit at its step: played on, the same rows."""
    with LiveRun(paper, running=False, log=log) as run:
        played(run)
        before = rows(run)
        run.seek(1.5)
        assert wait_for(lambda: run.request(lambda r: not r.seeking))
        follows = run.follows
        run.edit("observer.Gamma", [5e4, 5e4])
        played(run)
        after = rows(run)
        k = np.searchsorted(before[:, 0], 1.5 + 1e-9)
        np.testing.assert_array_equal(after[:k], before[:k])  # before the edit: the run as it was
        th = [COL["theta_hat_1"], COL["theta_hat_2"]]
        assert np.abs(after[-1, th] - before[-1, th]).max() > 0.01  # after it: re-estimated
        assert run.request(lambda r: r.scenario.observer.Gamma) == (5e4, 5e4)
        run.seek(1.0)  # before the edit: the settings of that time, and the controls follow
        assert wait_for(lambda: run.request(lambda r: not r.seeking))
        assert run.request(lambda r: r.scenario.observer.Gamma) == paper.observer.Gamma
        assert run.follows > follows
        snap = run.snapshot()
        assert [(e.t, e.key) for e in snap.edits] == [(1.5, "observer.Gamma")] and snap.edits_ahead == 1
        played(run)  # the edit lies ahead: applied again at t = 1.5
        np.testing.assert_array_equal(rows(run), after)
        assert run.request(lambda r: (r.scenario.observer.Gamma, len(r.events))) == ((5e4, 5e4), 1)


@pytest.mark.unit
def test_a_log_edit_at_1_survives_a_seek_to_half_and_back_to_3(paper, log):
    """Issue 20's case: Γ = 5e4 from t = 1, a seek to 0.5 and back to 3: Γ is 5e4 and θ̂
    is the re-estimated curve, which is ``rollobs estimate``'s run with that change at
    t = 1 (``core.driver.run``'s events). *Forget edits after t* then drops it: the run
    on from 0.5 has the old Γ, and a seek to 3 gives the original curve."""
    original = sc.estimate_log(paper, log.measured)
    with LiveRun(paper, running=False, log=log) as run:
        run.seek(1.0)
        assert wait_for(lambda: run.request(lambda r: not r.seeking and r.sim.t > 0.99))
        run.edit("observer.Gamma", [5e4, 5e4])
        run.seek(3.0)
        assert wait_for(lambda: run.request(lambda r: not r.seeking and r.sim.t > 2.99))
        edited = rows(run)
        run.seek(0.5)
        assert wait_for(lambda: run.request(lambda r: not r.seeking))
        assert run.request(lambda r: (r.sim.t, r.scenario.observer.Gamma)) == (pytest.approx(0.5), paper.observer.Gamma)
        run.seek(3.0)
        assert wait_for(lambda: run.request(lambda r: not r.seeking and r.sim.t > 2.99))
        assert run.request(lambda r: r.scenario.observer.Gamma) == (5e4, 5e4)
        np.testing.assert_array_equal(rows(run), edited)  # the edit survived, to the bit
        every = round(0.01 / paper.numerics.dt) // paper.output_every
        th = [COL["theta_hat_1"], COL["theta_hat_2"]]
        late = edited[:, 0] > 1.5
        assert np.abs(edited[late][-1, th] - original.theta_hat[::every][late][-1]).max() > 0.01
        # forget the edits after t = 0.5: the run from there is the original one
        run.seek(0.5)
        assert wait_for(lambda: run.request(lambda r: not r.seeking))
        run.forget_edits()
        assert run.snapshot().edits == ()
        run.seek(3.0)
        assert wait_for(lambda: run.request(lambda r: not r.seeking and r.sim.t > 2.99))
        got = rows(run)
        assert run.request(lambda r: r.scenario.observer.Gamma) == paper.observer.Gamma
    np.testing.assert_array_equal(got[:, th], original.theta_hat[::every])


@pytest.mark.unit
def test_on_a_log_the_plant_keys_and_recording_are_refused(paper, log):
    with LiveRun(paper, running=False, log=log) as run:
        run.edit("friction.theta_1", 2.0)
        run.edit("steering.front", {"kind": "sines", "amplitude": [], "omega": [], "offset": 0.0})
        run.record(True)
        snap = run.snapshot()
        notes = [run.notices.get(timeout=1.0) for _ in range(3)]
        assert run.rejections == 2 and snap.recording is None
        assert [n[0] for n in notes] == ["Not on a log", "Not on a log", "Not recorded"]
        run.open_log(None)  # back to the simulated plant: truth again
        run.step_once()
        snap = run.snapshot()
        assert snap.mode == "live" and np.isfinite(snap.value("theta_1"))


@pytest.mark.integration
def test_the_dashboard_opens_a_log_upload_csv_or_rrd_and_refuses_garbage_in_one_line(tmp_path):
    """What the upload button hands over: a CSV log, a recording as a log (named as the
    user's file), and bytes that are neither (one line naming the file, no temp path)."""
    from rollobs_app.dashboard.app import Dashboard  # (viser: only this test)

    rec = tmp_path / "run.rrd"
    traj = sc.simulate_scenario(sc.load(sc.resolve("paper_mu_split")).edits({"run.duration": 0.5}))
    with RrdWriter(rec, traj.scenario) as w:
        for i in range(len(traj.t)):
            w.handle({k: v[i][None] for k, v in traj.data.items()} | {"t": traj.t[i : i + 1]})
    d = Dashboard("paper_mu_split", port=free_port(), running=False, record_dir=tmp_path)
    try:
        assert d.open_log(SAMPLE.read_bytes(), "mine.csv").measured.duration == pytest.approx(3.0)
        log = d.open_log(rec.read_bytes(), "my run.rrd")
        assert log.path.name == "my run.rrd" and log.measured.duration == pytest.approx(0.5)
        for name, data in (("junk.csv", b"\x00\xff" * 100), ("junk.rrd", b"RRF2" + b"\x00" * 50)):
            with pytest.raises(LogError) as e:
                d.open_log(data, name)
            assert str(e.value).startswith(name) and "\n" not in str(e.value) and "upload-" not in str(e.value)
    finally:
        d.stop()


@pytest.mark.unit
def test_observer_variants_run_on_a_log_beside_the_main_observer(paper, log):
    """Variants on a log (``estimate``, the dashboard): every member reads the same log;
    each variant's θ̂ equals its own scenario's estimate on it, to the bit, and the main
    observer's is unchanged. In the live source a variant added restarts the log; its
    third value is its innovation ‖Y1 − Ŷ1‖ (no truth), and a seek back and on gives the
    same rows."""
    from rollobs_app.dashboard import readouts

    both = paper.edit("observer.variant", [{"name": "Γ ×10", "Gamma": [5e4, 5e4]}])
    traj = sc.estimate_log(both, log.measured)
    alone, own = sc.estimate_log(paper, log.measured), sc.estimate_log(both.variants()[0][1], log.measured)
    np.testing.assert_array_equal(traj.theta_hat, alone.theta_hat)
    np.testing.assert_array_equal(traj.variants["Γ ×10"].theta_hat, own.theta_hat)
    with LiveRun(paper, running=False, log=log) as run:
        run.step_once(500)
        run.edit("observer.variant", [{"name": "Γ ×10", "Gamma": [5e4, 5e4]}])
        assert run.request(lambda r: r.sim.n) == 0  # one member more: the log re-runs
        played(run)
        snap = run.snapshot()
        got = run.request(lambda r: r.variant_ring.last(len(r.variant_ring)).copy())
        ring = rows(run)
        run.seek(1.2)
        assert wait_for(lambda: run.request(lambda r: not r.seeking))
        played(run)
        np.testing.assert_array_equal(run.request(lambda r: r.variant_ring.last(len(r.variant_ring)).copy()), got)
    assert snap.variants == ("Γ ×10",) and not snap.truth
    every = round(0.01 / paper.numerics.dt) // paper.output_every
    np.testing.assert_array_equal(got[:, :2], own.theta_hat[::every])
    late = ring[:, 0] > 1.0
    innovation = np.linalg.norm(own.data["Y1"] - own.data["Y1_hat"], axis=1)[::every]
    np.testing.assert_allclose(got[late, 2], innovation[late], rtol=1e-12)
    table = readouts.variants(snap)
    assert "‖Y1 − Ŷ1‖" in table and "Γ ×10" in table and "%" not in table and table in readouts.readouts(snap)
