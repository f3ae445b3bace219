"""The dashboard's simulation thread, command queue and snapshots, and the server's
command line and stops, without a browser."""

import dataclasses
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from helpers import ROOT, rollobs, wait_for

from rollobs_app import scenario as sc
from rollobs_app.bench.browser import free_port, port_is_free
from rollobs_app.dashboard import live as lv
from rollobs_app.dashboard import readouts
from rollobs_app.dashboard.layout import layout
from rollobs_app.dashboard.live import LiveRun, Ring
from rollobs_app.models import DEFAULT, model

LAYOUT = layout(model(DEFAULT))  # the vehicle's ring columns
COL = LAYOUT.col


@pytest.fixture(scope="module")
def paper(compiled_engine):
    """The paper's run on a 1 ms grid: these tests count steps in milliseconds. (With
    the kernels loaded, a live run starts on the compiled engine, without a child
    process to compile them.)"""
    return sc.load(sc.resolve("paper_mu_split")).edits({"numerics.dt": 1e-3, "numerics.segments_per_step": 32})


class Clock:
    """The wall clock a live run paces itself by, moved by the test."""

    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


@pytest.mark.unit
def test_ring_keeps_the_last_rows_and_decimates_stably():
    r = Ring(10, 1)
    for i in range(25):
        r.append(np.array([i]))
    assert len(r) == 10
    assert r.last(4)[:, 0].tolist() == [21, 22, 23, 24]
    assert r.last(10, 3)[:, 0].tolist() == [15, 18, 21, 24]
    r.append(np.array([25]))  # a new row keeps the old decimated points where they were
    assert r.last(10, 3)[:, 0].tolist() == [18, 21, 24, 25]
    assert lv.decimation(6001) == 7 and lv.decimation(1000) == 1


@pytest.mark.unit
def test_a_pin_holds_the_run_since_t0_beyond_the_plot_ring(paper, monkeypatch):
    """A pin keeps the run from t = 0: HISTORY_RATE rows before the ring, the ring's
    full rate after, each row a sample the ring itself held, and the last friction change."""
    monkeypatch.setattr(lv, "MAX_WINDOW", 1.0)  # the ring holds 1 s: 6 s of run overflow it
    with LiveRun(paper, running=False) as run:
        run.step_once(6000)
        rows, t_change, start, edits = run.request(LiveRun.pin_rows)
        s = run.snapshot()
    t = rows[:, 0]
    assert t[0] == 0.0 and t[-1] == pytest.approx(6.0) and np.all(np.diff(t) > 0)
    np.testing.assert_allclose(np.diff(t[t < 4.9]), 1.0 / lv.HISTORY_RATE, rtol=1e-9)
    np.testing.assert_allclose(np.diff(t[t > 5.1]), 1.0 / lv.PLOT_RATE, rtol=1e-9)
    assert t_change == pytest.approx(5.0) and start == paper and edits == 0  # the paper's jump
    np.testing.assert_array_equal(rows[-1], s.row[LAYOUT.pin_idx])
    assert list(LAYOUT.pin_columns[:6]) == ["t", "theta_1", "theta_2", "theta_hat_1", "theta_hat_2", "norm_err"]
    assert set(LAYOUT.pin_columns[6:]) == {f"Y{k}{h}_{p}" for k in (1, 2) for h in ("", "_hat") for p in (1, 2)}


@pytest.mark.unit
def test_a_pin_lines_up_on_the_run_start_or_the_friction_change(paper):
    from rollobs_app.dashboard.plots import ALIGNS, Pin

    rows = np.array([[0.0, 1.0, 0.5, 0.0, 0.0, 1.0], [300.0, 1.0, 0.5, 1.0, 0.5, 1e-3]])
    rows = np.c_[rows, np.zeros((2, len(LAYOUT.pin_columns) - 6))]  # (the measurements, Ŷ: a pin's innovation)
    pin = Pin(rows, 245.0, "paper at t = 300", LAYOUT)
    with LiveRun(paper, running=False) as run:
        s = run.snapshot()
    now = dataclasses.replace(s, t=12.0, t_change=2.0)
    assert pin.shift(now, ALIGNS[0]) == (0.0, "on the run start (both count from t = 0)")
    shift, how = pin.shift(now, ALIGNS[1])
    assert shift == -243.0 and "245.00" in how and "2.00" in how
    assert pin.shift(dataclasses.replace(now, t_change=None), ALIGNS[1]) == (
        0.0,
        "on the run start: this run has no friction change yet",
    )
    np.testing.assert_allclose(pin.traces["rel"], [1.0, 0.0])


@pytest.mark.unit
def test_pause_step_reset(paper):
    clock = Clock()
    with LiveRun(paper, running=False, clock=clock) as run:
        s = run.snapshot()
        assert s.t == 0.0 and not s.running
        run.step_once()
        s = run.snapshot()
        assert s.t == pytest.approx(run.plot_every * run.sim.h)
        run.run()
        assert run.snapshot().running  # the run goes from the clock's now
        clock.now += 0.3
        assert wait_for(lambda: run.snapshot().t > 0.2)  # each poll publishes: no race with the fake clock
        run.pause()
        t = run.snapshot().t
        clock.now += 1.0  # a second later: paused, the run stays where it is
        assert [run.snapshot().t for _ in range(3)] == [t, t, t]
        run.reset()
        s = run.snapshot()
        assert s.t == 0.0 and len(s.window) == 1


@pytest.mark.unit
def test_real_time_pacing(paper):
    """Half speed: 0.5 s simulated per second of the clock, never ahead of it, and the
    speed measured as such."""
    clock = Clock()
    h = paper.numerics.dt
    with LiveRun(paper, running=True, speed=0.5, clock=clock) as run:
        assert run.snapshot().t == 0.0
        for k in range(1, 21):  # two seconds, a tenth at a time
            clock.now = 0.1 * k
            assert wait_for(lambda k=k: run.latest.t >= 0.05 * k - h - 1e-9), (k, run.latest.t)
            t = run.snapshot().t
            assert 0.05 * k - h - 1e-9 <= t <= 0.05 * k + 1e-9, (k, t)
        assert 0.45 < run.snapshot().rtf < 0.55


@pytest.mark.unit
def test_edits_are_coalesced_applied_and_logged(paper):
    with LiveRun(paper, running=False) as run:
        run.step_once(200)
        for v in (1.5, 1.7, 2.0):  # a slider drag
            run.edit("friction.theta_1", v)
        run.edit("observer.q", 80.0)
        s = run.snapshot()
        assert s.scenario.friction.theta_1 == ((0.0, 1.2), (0.2, 2.0))
        assert s.scenario.observer.q == 80.0
        assert [(e.key, e.value) for e in run.events] == [("friction.theta_1", 2.0), ("observer.q", 80.0)]
        run.step_once()
        assert run.snapshot().value("theta_1") == 2.0


@pytest.mark.unit
def test_a_bad_value_is_rejected_with_a_notice(paper):
    with LiveRun(paper, running=False) as run:
        run.edit("observer.q", -1.0)
        s = run.snapshot()
        assert s.scenario.observer.q == paper.observer.q
        assert run.rejections == 1
        title, body, _ = run.notices.get(timeout=1)
        assert "rejected" in title and "observer.q" in body


@pytest.mark.unit
def test_a_numerics_change_restarts(paper):
    with LiveRun(paper, running=False) as run:
        run.step_once(100)
        run.edit("numerics", {"scheme": "upwind", "dt": 1e-3 / 12, "dxi": 0.02, "segments_per_step": 32})
        s = run.snapshot()
        assert s.t == 0.0 and s.scenario.numerics.scheme == "upwind"
        assert "Restarted" in run.notices.get(timeout=1)[0]
        run.step_once()
        assert run.snapshot().t == pytest.approx(0.01)


@pytest.mark.unit
def test_divergence_pauses_with_a_message_and_reset_recovers(paper):
    with LiveRun(paper, running=False) as run:
        run.edit("observer.Gamma", [1e12, 1e12])  # from t = 0: through the initial transient
        run.run()
        assert wait_for(lambda: run.latest.status == "diverged")
        s = run.latest
        assert not s.running and "diverged at t" in s.message
        assert "diverged" in run.notices.get(timeout=1)[0]
        assert np.all(np.isfinite(s.window[:, s.known]))
        run.run()  # refused while diverged
        assert not run.snapshot().running
        run.reset()  # the divergence paused it, not the user: reset runs again
        assert wait_for(lambda: run.latest.t > 0.1 and run.latest.status == "running")
        assert run.latest.running
        assert run.latest.scenario.observer.Gamma == paper.observer.Gamma
        run.reset()
        run.edit("observer.Gamma", [1e12, 1e12])
        assert wait_for(lambda: run.latest.status == "diverged")
        run.pause()  # the user's own pause is kept through a reset
        run.reset()
        s = run.snapshot()
        assert s.t == 0.0 and s.status == "running" and not s.running


@pytest.mark.unit
def test_memory_stays_bounded_and_frames_are_decimated(paper, monkeypatch):
    monkeypatch.setattr(lv, "MAX_WINDOW", 2.0)
    monkeypatch.setattr(lv, "PATH_SECONDS", 1.0)
    with LiveRun(paper, running=False, window=60.0) as run:
        run.step_once(3500)
        s = run.snapshot()
        assert run.ring.capacity == 201 and len(run.path) <= 21
        assert len(s.window) <= lv.MAX_POINTS + 1
        assert s.window[-1, COL["t"]] == pytest.approx(3.5)
        assert s.window[0, COL["t"]] >= 3.5 - 2.0 - 1e-9


@pytest.mark.integration  # seconds of wall time: the slowdown adapts once a second
def test_a_run_behind_its_speed_publishes_less_often(paper):
    """Asked 10× of a run that cannot go that fast, the snapshots slow to PUBLISH_HZ / MAX_SLOWDOWN
    (the browsers then take less of the CPU); asked a speed it keeps, they stay at
    PUBLISH_HZ."""

    def rate(run, n=5):
        """Snapshots a second over the time the next ``n`` take."""
        v0, t0 = run.latest.version, time.perf_counter()
        assert wait_for(lambda: run.latest.version >= v0 + n)
        return (run.latest.version - v0) / (time.perf_counter() - t0)

    slow = paper.edit("numerics.dt", 2e-5).edit("numerics.dxi", 0.01).edit("numerics.scheme", "upwind")
    with LiveRun(slow, speed=10.0) as run:
        assert wait_for(lambda: run.slowdown == lv.MAX_SLOWDOWN)
        assert rate(run) <= lv.PUBLISH_HZ / lv.MAX_SLOWDOWN * 1.25
        assert run.latest.rtf < 9.7
    clock = Clock()  # a run that keeps up, on a clock the test moves: a little over one interval at a time
    with LiveRun(paper, speed=0.1, clock=clock) as run:
        v0 = run.latest.version
        for _ in range(3 * int(lv.PUBLISH_HZ)):  # three seconds of it: the rate is checked (and kept) each second
            v = run.latest.version
            clock.now += 1.025 / lv.PUBLISH_HZ
            assert wait_for(lambda v=v: run.latest.version > v)
        assert run.slowdown == 1 and (run.latest.version - v0) / clock.now >= 0.8 * lv.PUBLISH_HZ


class FakeWriter:
    made = []

    def __init__(self, path, scenario, batch_frames=50, batch_seconds=None):
        self.path, self.scenario = path, scenario
        self.every = 10
        self.frames, self.events, self.closed = [], [], False
        FakeWriter.made.append(self)

    def handle(self, sample):
        self.frames.append(float(sample["t"][0]))

    def event(self, ev):
        self.events.append(ev)

    def send(self):
        pass

    def close(self, summary=None):
        self.closed = True


@pytest.mark.unit
def test_recording_starts_from_t0_and_restarts_on_reset(paper, tmp_path):
    FakeWriter.made = []
    run = LiveRun(paper, running=False, writer_factory=FakeWriter, record_dir=tmp_path).start()
    try:
        run.step_once(100)
        run.edit("observer.psi", 30.0)
        run.step_once(100)
        run.record(True)
        run.step_once(50)
        run.edit("observer.psi", 40.0)
        s = run.snapshot()
        w = FakeWriter.made[0]
        assert s.recording is not None
        # the file re-simulates: the run's t = 0 scenario plus every change so far
        assert w.scenario == paper
        assert [(e.t, e.value) for e in w.events] == [(pytest.approx(0.1), 30.0), (pytest.approx(0.25), 40.0)]
        assert w.frames == pytest.approx([0.2, 0.21, 0.22, 0.23, 0.24, 0.25])
        run.reset()
        run.snapshot()
        assert w.closed and len(FakeWriter.made) == 2 and FakeWriter.made[1].scenario == paper
    finally:
        run.stop()
    assert FakeWriter.made[1].closed
    assert not run.alive


# --- the server without a browser: `rollobs serve`, binding, clean stops ----------------------
@pytest.mark.integration
@pytest.mark.parametrize("sig, host", [(signal.SIGTERM, "127.0.0.1"), (signal.SIGINT, "127.0.0.2")])
def test_serve_prints_the_url_warns_off_loopback_and_stops_cleanly(sig, host):
    """`rollobs serve` prints its URL (only that), warns when bound beyond 127.0.0.1,
    and Ctrl-C (SIGINT) or `kill` (SIGTERM) stop it with status 0 and the port free."""
    port = free_port()
    p = subprocess.Popen(
        [sys.executable, "-m", "rollobs_app", "serve", "--host", host, "--port", str(port)],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        line = p.stdout.readline()
        assert line.startswith(f"rollobs dashboard: http://{host}:{port}"), line
        assert not port_is_free(port, host)
        p.send_signal(sig)
        out, err = p.communicate(timeout=30)
    finally:
        p.kill()
    assert p.returncode == 0, err
    assert "stopping" in out and "Traceback" not in err
    assert ("warning: serving on 127.0.0.2" in err) == (host != "127.0.0.1")
    assert port_is_free(port, host)


@pytest.mark.unit
def test_replay_of_a_bad_file_is_one_line_and_starts_no_server(tmp_path):
    bad = tmp_path / "notes.rrd"
    bad.write_bytes(b"not a recording")
    r = rollobs("replay", bad, "--port", free_port())
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr.startswith("rollobs: error: ") and r.stderr.count("\n") == 1, r.stderr


@pytest.mark.parametrize(
    "args,message",
    [
        (["--log", "{bad}"], "not a text CSV"),
        (["--log", "{missing}"], "cannot read"),
        (["--log", "{good}", "--record", "{dir}"], "--record records the simulated plant"),
        (["other.toml", "--scenario", "paper_mu_split"], "two scenarios"),
    ],
)
@pytest.mark.unit
def test_serve_on_a_bad_log_is_one_line_and_starts_no_server(tmp_path, args, message):
    bad = tmp_path / "bad.csv"
    bad.write_bytes(b"\x00\x01 binary")
    names = dict(
        bad=bad, missing=tmp_path / "none.csv", good=ROOT / "tests" / "data" / "synthetic_log.csv", dir=tmp_path / "rec"
    )
    argv = [a.format(**names) for a in args]
    r = rollobs("serve", *argv, "--port", free_port())
    assert r.returncode == 2 and r.stdout == "", r.stderr
    assert r.stderr.startswith("rollobs: error: ") and r.stderr.count("\n") == 1 and message in r.stderr, r.stderr


def served(*argv) -> tuple[int, str]:
    """``rollobs *argv`` (a dashboard) until it prints its URL, then SIGTERM: (exit status, stderr)."""
    p = subprocess.Popen(
        [sys.executable, "-m", "rollobs_app", *argv, "--port", str(free_port())],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert p.stdout.readline().startswith("rollobs dashboard: http://127.0.0.1:")
        p.send_signal(signal.SIGTERM)
        out, err = p.communicate(timeout=30)
    finally:
        p.kill()
    return p.returncode, err


@pytest.mark.integration
def test_serve_takes_a_model_file_and_the_models_scenarios():
    assert served("serve", "--model", str(ROOT / "examples" / "my_model.py")) == (0, "")
    assert served("serve", "lugre_gentle_braking") == (0, "")


@pytest.mark.integration
def test_serve_on_a_log_prints_the_url_and_stops_cleanly():
    code, err = served(
        "serve", "--scenario", "paper_mu_split", "--log", str(ROOT / "tests" / "data" / "synthetic_log.csv")
    )
    assert code == 0 and err == "", err


@pytest.mark.integration
def test_replay_of_a_file_cut_short_serves_it_with_a_warning(tmp_path):
    data = (ROOT / "tests" / "data" / "golden_1s.rrd").read_bytes()
    cut = tmp_path / "cut.rrd"
    cut.write_bytes(data[: int(0.6 * len(data))])
    code, err = served("replay", str(cut))
    assert code == 0
    assert err.startswith(f"rollobs: warning: {cut}: recording cut short (no footer): read up to t = ")
    assert err.count("\n") == 1, err


@pytest.mark.integration
def test_stop_finalises_the_recording_joins_the_threads_and_frees_the_port(paper, tmp_path):
    recording = pytest.importorskip("rollobs_app.io.rrd")
    from rollobs_app.dashboard.app import Dashboard

    d = Dashboard(paper, port=free_port(), record_dir=tmp_path).start()
    port = d.port
    d.live.record(True)
    assert wait_for(lambda: d.live.latest.recording is not None and d.live.latest.t > 0.3)
    path = d.live.latest.recording
    d.stop()
    assert not d.alive
    assert port_is_free(port)
    traj, info = recording.load_recording(path)
    assert not info.truncated and info.end is not None  # the footer and the end property were written
    assert traj.status == "finished" and traj.t[-1] > 0.3


@pytest.mark.unit
def test_the_readout_says_when_the_steering_no_longer_excites(paper):
    """No steering for a whole PE window: the readout says θ̂ is frozen and why; the
    paper's steering does not get that warning. A negligible error prints as ≈ 0."""
    from rollobs_app.dashboard import readouts

    flat = paper.edits({"steering.front.amplitude": [], "steering.front.omega": [], "steering.front.phase": []})
    for scenario, frozen in ((flat, True), (paper, False)):
        with LiveRun(scenario, running=False, speed=50.0) as run:
            run.run()
            assert wait_for(lambda: run.latest.t > 1.2)
            run.pause()
            snap = run.snapshot()
            text = readouts.readouts(snap)
        assert ("θ̂ frozen: the steering no longer excites the tyres" in text) == frozen, text
    pe = snap.value("pe_level")  # the paper's steering; the threshold is the scenario's run.pe_threshold
    below, above = (
        dataclasses.replace(snap, scenario=scenario.edits({"run.pe_threshold": x})) for x in (pe / 2, min(2 * pe, 1.0))
    )
    assert pe > 0 and "θ̂ frozen" not in readouts.readouts(below) and "θ̂ frozen" in readouts.readouts(above)
    with LiveRun(paper, running=False) as run:
        snap = run.snapshot()
    row = snap.row.copy()
    row[COL["norm_err"]], row[COL["norm_true"]] = 1e-20, 3.0
    assert "‖(X̃, z̃)‖ = ≈ 0" in readouts.readouts(dataclasses.replace(snap, row=row))


@pytest.mark.unit
def test_a_steering_edit_from_the_page_ramps_the_angle_and_y1_has_no_jump(paper):
    """The offset control raised by 0.05 rad at t = 0.5: with the default ramp (0.2 s), δ
    moves by at most 1.5 × 0.05 × 10 ms / 0.2 s (the Hermite ramp's top rate) plus the
    signal's own 1.4 mrad per plot frame, and Y1 changes over 5× less per frame than with a step
    (measured: 0.19 against 2.06 m/s)."""
    jumps = {}
    for ramp in (0.0, 0.2):
        with LiveRun(paper.edits({"steering.ramp": ramp}), running=False) as run:
            run.step_once(500)
            run.snapshot()
            run.edit("steering.front.offset", 0.05)
            run.step_once(500)
            s = run.snapshot()
            after = s.col("t") > 0.3  # past the start's transient
            jumps[ramp] = [np.abs(np.diff(s.col(c)[after])).max() for c in ("delta_1", "Y1_1")]
            assert s.value("delta_1") == pytest.approx(paper.steering.front(1.0)[0] + 0.05, abs=1e-15)
    assert jumps[0.0][0] > 0.045 and jumps[0.2][0] < 1.5 * 0.05 * 0.01 / 0.2 + 0.0014
    assert jumps[0.2][1] < jumps[0.0][1] / 5


@pytest.mark.integration
def test_the_window_csv_has_each_variants_columns_as_run_export_and_the_pins(paper, tmp_path):
    """*Download CSV (window)*: every column ``rollobs run --export`` writes for an observer
    variant (suffixed ``__<name>``), with its values at the window's times, and, with a
    pin, the pin's columns prefixed ``pinned_`` (its θ̂ at the same times as drawn)."""
    import csv
    import io as io_

    from rollobs_app.bench.browser import free_port
    from rollobs_app.dashboard.app import Dashboard

    both = paper.edits({"observer.variant": [{"name": "Γ ×10", "Gamma": [5e4, 5e4]}], "run.duration": 1.0})
    traj = sc.simulate_scenario(both)
    d = Dashboard(both, port=free_port(), running=False, record_dir=tmp_path).start()
    try:
        d.live.step_once(2000)  # 1 s
        assert wait_for(lambda: d.live.snapshot().t >= 1.0 - 1e-9)
        d.pin_now()
        name, data = d.window_csv()
    finally:
        d.stop()
    table = list(csv.reader(io_.StringIO(data.decode())))
    head, body = table[0], np.array(table[1:], float)
    exported = traj.series()
    suffixed = [c for c in exported if "__" in c]
    assert suffixed and all(c.endswith("__Γ_10") for c in suffixed)
    assert set(suffixed) <= set(head)  # every variant column the export has
    body = body[body[:, head.index("t")] <= traj.t[-1] + 1e-12]  # (the run's 1 s)
    t = body[:, head.index("t")]
    rows = np.searchsorted(traj.t, t - 1e-12)
    assert np.allclose(traj.t[rows], t, atol=1e-12)
    for c in ("theta_hat_1__Γ_10", "vy_hat__Γ_10", "norm_err__Γ_10"):
        np.testing.assert_allclose(body[:, head.index(c)], exported[c][rows], rtol=1e-9, atol=1e-12)
    assert {"pinned_theta_hat_1", "pinned_theta_hat_2", "pinned_norm_err"} <= set(head)
    np.testing.assert_array_equal(body[:, head.index("pinned_theta_hat_1")], body[:, head.index("theta_hat_1")])


@pytest.mark.unit
def test_log_plots_floor_at_their_own_smallest_value():
    """The log₁₀ plots draw a V of 1e-18 at −18 (not at a floor of 1e-14, which reads as a
    stuck signal); a zero is drawn at the data's own smallest positive value."""
    from rollobs_app.dashboard.plots import _log

    np.testing.assert_allclose(_log(np.array([1.0, 1e-10, 1e-18, 0.0])), [0.0, -10.0, -18.0, -18.0])
    assert np.all(np.isfinite(_log(np.zeros(3))))


@pytest.mark.unit
def test_a_live_run_stops_at_its_scenarios_end_says_so_and_run_goes_on(paper):
    short = paper.edit("run.duration", 0.2)
    with LiveRun(short, speed=100.0, stop_at_end=True) as run:
        assert wait_for(lambda: run.snapshot().status == "finished", 60.0)
        s = run.snapshot()
        assert s.t == pytest.approx(0.2) and not s.running and s.t_end == pytest.approx(0.2)
        assert "stopped at its end" in readouts.status(s)
        viewer = readouts.status(s, controls=False)  # a classroom's viewer has no Run to press
        assert "stopped at its end" in viewer and "Run goes on" in readouts.status(s) and "Run" not in viewer
        run.run()  # Run goes on with the last inputs
        assert wait_for(lambda: run.snapshot().t > 0.3, 60.0)
        run.restart()  # a new run stops at the end again
        assert wait_for(lambda: run.snapshot().status == "finished", 60.0)
    with LiveRun(short, speed=100.0) as run:  # the library's default: on and on
        assert wait_for(lambda: run.snapshot().t > 0.3, 60.0)
