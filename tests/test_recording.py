"""Rerun recordings: writing, reading back, re-simulating, damaged files, the CLI."""

from __future__ import annotations

import os
import shutil
import signal
import struct
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
from helpers import ROOT, assert_one_line_error, rollobs, scenario_file, short, wait_for

from rollobs_app.cli import main
from rollobs_app.core.metrics import summary
from rollobs_app.core.problem import Event
from rollobs_app.io import rrd as R
from rollobs_app.io.rrd import writer as W
from rollobs_app.scenario import load, loads, simulate_scenario

DATA = ROOT / "tests" / "data"
RERUN = shutil.which("rerun", path=str(Path(sys.executable).parent)) or shutil.which("rerun")
EVENTS = [
    Event(t=0.2, step=200, key="friction.theta_1", value=0.9),
    Event(t=0.3, step=300, key="steering.front.offset", value=0.02),  # ramps over 0.2 s
    Event(t=0.35, step=350, key="observer.Gamma", value=[3000.0, 3000.0]),
]


def record(path, scenario, events=(), **kw):
    """A live run recorded to ``path``; the live Trajectory (at 1000 Hz)."""
    with R.RrdWriter(path, scenario, **kw) as w:
        for ev in events:
            w.event(ev)
        traj = simulate_scenario(scenario, events=list(events), sinks=[w])
        w.close(summary(traj))
    return traj


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    path = tmp_path_factory.mktemp("rec") / "short.rrd"
    live = record(path, short(fine=True), EVENTS)
    return path, live


# --- writing and reading back ---------------------------------------------------------
@pytest.mark.unit
def test_read_back_equals_the_live_run(recorded):
    path, live = recorded
    traj = R.read(path)
    assert traj.status == "finished"
    np.testing.assert_allclose(np.diff(traj.t), 0.01, atol=1e-12)  # 100 Hz
    assert traj.t[0] == 0.0 and traj.t[-1] == pytest.approx(0.5)
    idx = np.round(traj.t / 1e-3).astype(int)
    np.testing.assert_array_equal(traj.t, live.t[idx])
    assert set(traj.data) == set(live.data)
    for key, value in traj.data.items():
        expected = live.data[key][idx]
        assert value.shape == expected.shape, key
        if key in ("z", "z_hat"):  # float32 line strips
            np.testing.assert_allclose(value, expected, rtol=2e-7, atol=1e-9, err_msg=key)
        else:  # float64 scalars: exact
            np.testing.assert_array_equal(value, expected, err_msg=key)
    assert traj.events == EVENTS
    assert traj.scenario == short(fine=True)
    np.testing.assert_array_equal(traj.xi, live.xi)
    assert list(traj.series()) == list(live.series())


@pytest.mark.integration
def test_properties_blueprint_and_verify(recorded):
    path, _ = recorded
    info = R.info(path)
    assert info.schema == R.SCHEMA_VERSION and info.version and info.seed == 0
    assert info.application_id == "rollobs" and info.end["status"] == "finished" and info.end["frames"] == 51
    assert info.summary["theta_hat_final"] and loads(info.toml) == short(fine=True)
    from rerun.chunk import RrdReader

    assert len(RrdReader(path).blueprints()) == 1
    out = subprocess.run([RERUN, "rrd", "verify", str(path)], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr


@pytest.mark.unit
def test_resimulate_reproduces_the_numbers_with_the_changes(recorded):
    path, live = recorded
    again = R.resimulate(path)
    assert again.events == EVENTS
    for key in live.data:
        np.testing.assert_array_equal(again.data[key], live.data[key], err_msg=key)
    # the changes did act: θ_1 is 0.9 after t = 0.2 (the sample at 0.2 precedes the change)
    assert again.theta[200, 0] == 1.2 and again.theta[201, 0] == 0.9


@pytest.mark.unit
def test_every_writer_is_its_own_recording(tmp_path):
    a = R.RrdWriter(tmp_path / "a.rrd", short(fine=True))
    b = R.RrdWriter(tmp_path / "b.rrd", short(fine=True))
    a.close()
    b.close()
    assert a.recording_id != b.recording_id
    assert R.recordings(tmp_path / "a.rrd") == [a.recording_id]
    w = R.RrdWriter(tmp_path / "c.rrd", short(fine=True), recording_id="fixed-id")
    w.close()
    assert R.info(tmp_path / "c.rrd").recording_id == "fixed-id"


@pytest.mark.unit
def test_every_follows_the_record_rate(tmp_path):
    w = R.RrdWriter(tmp_path / "r.rrd", short(0.5, "record_rate = 50.0\n", fine=True))
    w.close()
    assert w.every == 20
    assert R.RrdWriter(tmp_path / "s.rrd", short(fine=True)).every == 10


@pytest.mark.unit
def test_golden_file_still_reads():
    """A recording written by rollobs 0.1.0 (schema 1): later versions must read it."""
    traj = R.read(DATA / "golden_1s.rrd")
    # 0.1.0 applied a steering edit at once: a recording without steering.ramp re-runs so
    assert traj.scenario == load(DATA / "golden_1s.toml").edit("steering.ramp", 0.0)
    assert traj.events == [Event(t=0.5, step=500, key="friction.theta_1", value=0.9)]
    assert traj.status == "finished" and len(traj.t) == 101
    expected = np.loadtxt(DATA / "golden_1s.csv", delimiter=",", skiprows=1)
    header = (DATA / "golden_1s.csv").read_text().splitlines()[0].split(",")
    series = traj.series()
    # what 0.1.0 wrote reads the same; later versions derive the steering rates too
    assert [n for n in series if n not in ("ddelta_1", "ddelta_2")] == header
    for j, name in enumerate(header):
        np.testing.assert_allclose(series[name], expected[:, j], rtol=1e-9, atol=1e-12, err_msg=name)
    # the profiles: the plant starts at z = 0.3 on the whole patch, the observer at 0
    assert traj.z.shape == (101, 2, 51)
    np.testing.assert_allclose(traj.z[0], 0.3, rtol=1e-7)
    assert np.all(traj.z_hat[0] == 0.0)
    assert traj.theta[50, 0] == 1.2 and traj.theta[51, 0] == 0.9  # the stored change, after t = 0.5
    assert R.info(DATA / "golden_1s.rrd").schema == 1


@pytest.mark.unit
def test_paused_playback_hands_the_same_snapshot_until_a_seek():
    """A paused playback has nothing new to send (the UI loop pushes a frame only for a
    new snapshot); a seek gives a new one, at the sample at or before the asked time."""
    from rollobs_app.dashboard.playback import Playback

    pb = Playback(R.read(DATA / "golden_1s.rrd"), "golden_1s.rrd")
    pb.pause()
    a = pb.snapshot()
    assert pb.snapshot() is a and not a.running
    pb.seek(0.505)
    b = pb.snapshot()
    assert b is not a and b.version > a.version and b.t == 0.5 and pb.snapshot() is b
    pb.play()
    assert pb.snapshot() is not b
    rows, t_change, start, edits = pb.pin_rows(0.755)  # what a pin keeps: the recording so far
    assert rows[0, 0] == 0.0 and rows[-1, 0] == 0.75 and len(rows) == 76
    assert t_change == pytest.approx(0.51) and start == pb.traj.scenario and edits == 1  # first row after


# --- damaged and foreign files ---------------------------------------------------------
@pytest.mark.unit
def test_cut_short_file_reads_as_far_as_it_goes(tmp_path):
    path = tmp_path / "full.rrd"
    live = record(path, short(fine=True), EVENTS, batch_frames=5)  # frames reach the file in batches of 5
    data = path.read_bytes()
    cut = tmp_path / "cut.rrd"
    cut.write_bytes(data[: int(len(data) * 0.6)])  # ends inside a message, no footer
    with pytest.warns(R.RecordingTruncated, match="cut short"):
        traj = R.read(cut)
    assert traj.status == "truncated" and "read up to t =" in traj.message
    assert 0.0 < traj.t[-1] < 0.5
    idx = np.round(traj.t / 1e-3).astype(int)
    np.testing.assert_array_equal(traj.theta_hat, live.theta_hat[idx])
    assert traj.events == EVENTS  # the events property is written at every change


KILLED = """
import os, sys
sys.path.insert(0, {root!r})
from rollobs_app.io import rrd as R
from rollobs_app.scenario import simulate_scenario
from rollobs_app.scenario import loads
sc = loads('[run]\\nduration = 0.5\\n')
w = R.RrdWriter({path!r}, sc, batch_frames=10)
simulate_scenario(sc, sinks=[w])
w.rec.flush()
os._exit(0)  # killed: no close, no footer
"""


@pytest.mark.integration
def test_file_of_a_killed_writer(tmp_path):
    path = tmp_path / "killed.rrd"
    subprocess.run([sys.executable, "-c", KILLED.format(root=str(ROOT), path=str(path))], check=True, timeout=120)
    with pytest.warns(R.RecordingTruncated):
        traj = R.read(path)
    assert traj.status == "truncated"
    assert traj.t[-1] == 0.49  # every full batch of 10 frames sent before the kill is there
    assert traj.scenario.run.duration == 0.5  # the static properties went in at start
    assert R.info(path).end is None


@pytest.mark.unit
def test_batches_are_capped_in_wall_time_and_sent_on_request(tmp_path):
    """A writer with large batches (a live recording) hands its frames to Rerun once the
    oldest is ``batch_seconds`` old, or when asked (``send``), not only when a batch fills."""
    from rollobs_app.core.simulation import Simulation

    sc = short(fine=True)
    sim = Simulation(sc.problem())
    w = R.RrdWriter(tmp_path / "capped.rrd", sc, batch_frames=1000, batch_seconds=0.2)

    def frame():
        sim.step(w.every)
        w.handle(sim.sample())

    now = [100.0]
    w.clock = lambda: now[0]  # the wall clock, as the test says it is
    frame()  # the oldest frame's age counts from here
    for _ in range(2):
        now[0] += 0.09
        frame()
    sent_early = w.sent  # 0.18 s old
    now[0] += 0.07
    frame()  # the oldest buffered frame is now over 0.2 s old: all four go
    sent_late = w.sent
    frame()
    frame()
    w.send()
    assert (sent_early, sent_late, w.sent) == (0, 4, 6)
    w.close()
    assert len(R.read(tmp_path / "capped.rrd").t) == 6


def make_other(path: Path, app="other_app", timeline="sim_time", properties=False):
    import rerun as rr

    rec = rr.RecordingStream(app, recording_id=f"rec-{app}-{timeline}")
    rec.save(path)
    if properties:
        rec.send_property("rollobs", rr.AnyValues(schema=1, version="0.1.0", seed=0))
        rec.send_property("scenario", rr.AnyValues(toml=short(fine=True).dumps()))
    for k in range(5):
        if timeline == "sim_time":
            rec.set_time("sim_time", duration=0.01 * k)
        else:
            rec.set_time(timeline, sequence=k)
        rec.log("norms", rr.Scalars([1.0, 2.0, 3.0]))
    rec.flush()
    rec.disconnect()


def damaged(kind: str, tmp_path: Path, good: Path) -> Path:
    path = tmp_path / f"{kind}.rrd"
    if kind == "text":
        path.write_text("t,vy\n0,1\n")
    elif kind == "empty":
        path.write_bytes(b"")
    elif kind == "corrupt":  # one spot: the payload's start of the message in the middle of the file (its
        # chunk's own header, which never decodes; flipped bytes in a chunk's float data decode, as other numbers)
        data = bytearray(good.read_bytes())
        at, mid = 12, len(data) // 2  # rerun 0.41 framing: a 12-byte header, then u64 kind, u64 length, payload
        while at + 16 <= len(data):
            kind_, length = struct.unpack_from("<QQ", data, at)
            if kind_ == 0 or at + 16 + length > mid:
                break
            at += 16 + length
        at += 16
        data[at : at + 256] = bytes(b ^ 0x5A for b in data[at : at + 256])
        path.write_bytes(bytes(data))
    elif kind == "other_app":
        make_other(path)
    elif kind == "no_sim_time":
        make_other(path, app="rollobs", timeline="frame", properties=True)
    elif kind == "no_properties":
        make_other(path, app="rollobs")
    return path


@pytest.mark.parametrize(
    "kind, message",
    [
        ("text", "not a Rerun recording"),
        ("empty", "not a Rerun recording"),
        ("corrupt", "corrupt recording"),
        ("other_app", "a recording of the application 'other_app', not of rollobs"),
        ("no_sim_time", "has no sim_time timeline"),
        ("no_properties", "not a rollobs recording"),
    ],
)
@pytest.mark.unit
def test_bad_files_are_refused_in_one_line(kind, message, recorded, tmp_path, capsys):
    path = damaged(kind, tmp_path, recorded[0])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(R.RecordingError, match=message) as e:
            R.read(path)
    assert "\n" not in str(e.value) and str(path) in str(e.value)
    line = assert_one_line_error(rollobs("replay", path, "--summary"))
    assert message in line


@pytest.mark.unit
def test_missing_file_and_newer_schema(tmp_path, capsys, monkeypatch):
    assert "no such file" in assert_one_line_error(rollobs("replay", tmp_path / "nope.rrd", "--summary"))
    monkeypatch.setattr(W, "SCHEMA_VERSION", 99)
    w = R.RrdWriter(tmp_path / "new.rrd", short(fine=True))
    w.close()
    monkeypatch.setattr(W, "SCHEMA_VERSION", 1)
    with pytest.raises(R.RecordingError, match="newer rollobs .recording schema 99.; this one reads schemas up to 1"):
        R.read(tmp_path / "new.rrd")


@pytest.mark.unit
def test_write_errors_are_found_up_front(tmp_path, capsys):
    with pytest.raises(R.RecordingError, match="does not exist"):
        R.RrdWriter(tmp_path / "missing" / "x.rrd", short(fine=True))
    with pytest.raises(R.RecordingError, match="is a directory"):
        R.RrdWriter(tmp_path, short(fine=True))
    line = assert_one_line_error(rollobs("run", "paper_mu_split", "--rrd", tmp_path / "missing" / "x.rrd", "--quiet"))
    assert "does not exist" in line
    if os.geteuid() != 0:  # root writes anywhere
        ro = tmp_path / "ro"
        ro.mkdir(mode=0o500)
        with pytest.raises(R.RecordingError, match="cannot write"):
            R.RrdWriter(ro / "x.rrd", short(fine=True))


NO_FRAMES = """
import os, sys
sys.path.insert(0, {root!r})
from rollobs_app.io import rrd as R
from rollobs_app.scenario import loads
w = R.RrdWriter({path!r}, loads('[run]\\nduration = 0.5\\n'))
os._exit(0)  # killed before the first batch of frames
"""


@pytest.mark.integration
def test_killed_before_the_first_frame_is_refused_in_one_line(tmp_path, capsys):
    path = tmp_path / "empty-run.rrd"
    subprocess.run([sys.executable, "-c", NO_FRAMES.format(root=str(ROOT), path=str(path))], check=True, timeout=120)
    assert path.stat().st_size > 0  # the properties went in at start
    line = assert_one_line_error(rollobs("replay", path, "--summary"))
    assert "cut short (no footer) before its first frame" in line


@pytest.mark.unit
def test_closed_writer_refuses_frames(tmp_path):
    w = R.RrdWriter(tmp_path / "x.rrd", short(fine=True))
    w.close()
    w.close()  # idempotent
    with pytest.raises(R.RecordingError, match="closed"):
        w.event(Event(t=0.0, step=0, key="observer.q", value=40.0))


# --- the command line ------------------------------------------------------------------
@pytest.mark.unit
def test_a_recording_that_is_not_one_is_one_line(tmp_path):
    """--from, replay and figures read .rrd files: text or garbage given as one is one line."""
    from test_scenario import NOT_UTF8

    for data in (NOT_UTF8["random bytes"], NOT_UTF8["UTF-16 with BOM"], b""):
        path = tmp_path / "bad.rrd"
        path.write_bytes(data)
        for cmd in (
            ["run", "--from", str(path), "--quiet"],
            ["replay", str(path), "--summary"],
            ["figures", str(path), "--out", str(tmp_path / "fig")],
        ):
            out = rollobs(*cmd)
            if cmd[0] == "figures" and "matplotlib" in out.stderr:
                continue
            assert_one_line_error(out, str(path))


@pytest.mark.unit
def test_a_recording_with_an_event_a_run_cannot_carry_out_is_refused_when_loaded(tmp_path):
    base = short(0.2)
    path = tmp_path / "dt.rrd"
    with R.RrdWriter(path, base) as w:
        w.event(Event(t=0.1, step=100, key="numerics.dt", value=1e-3))
        simulate_scenario(base, sinks=[w])  # the frames, as recorded before the change was made
        w.close()
    assert_one_line_error(rollobs("run", "--from", path, "--quiet"), str(path))
    # the recording's series still replay
    assert rollobs("replay", path, "--summary").returncode == 0


@pytest.mark.integration
def test_replay_export_equals_the_live_export(tmp_path):
    scen = scenario_file(tmp_path, short(0.5))
    rrd, live_csv, rep_csv = tmp_path / "run.rrd", tmp_path / "live.csv", tmp_path / "replay.csv"
    out = rollobs("run", scen, "--rrd", rrd, "--export", live_csv, "--quiet")
    assert out.returncode == 0, out.stderr
    out = rollobs("replay", rrd, "--export", rep_csv)
    assert out.returncode == 0, out.stderr
    assert "51 frames at 100 Hz" in out.stdout and "final θ̂" in out.stdout
    live_head, rep_head = live_csv.read_text().splitlines()[0], rep_csv.read_text().splitlines()[0]
    assert live_head == rep_head
    live = np.loadtxt(live_csv, delimiter=",", skiprows=1)
    rep = np.loadtxt(rep_csv, delimiter=",", skiprows=1)
    assert len(live) == 501 and len(rep) == 51
    rows = np.searchsorted(live[:, 0], rep[:, 0] - 1e-9)
    np.testing.assert_allclose(live[rows, 0], rep[:, 0], atol=1e-12)
    f32 = np.finfo(np.float32)
    np.testing.assert_allclose(rep, live[rows], rtol=f32.eps, atol=f32.tiny)
    # and `run --from` re-runs it to the very same export
    again = tmp_path / "again.csv"
    out = rollobs("run", "--from", rrd, "--export", again, "--quiet")
    assert out.returncode == 0, out.stderr
    assert again.read_text() == live_csv.read_text()


@pytest.mark.integration
def test_run_from_carries_the_changes(recorded, tmp_path, capsys):
    path, live = recorded
    rrd2 = tmp_path / "again.rrd"
    assert main(["run", "--from", str(path), "--rrd", str(rrd2), "--quiet"]) == 0
    capsys.readouterr()
    again = R.read(rrd2)
    assert again.events == EVENTS  # a re-run's own recording re-simulates too
    idx = np.round(again.t / 1e-3).astype(int)
    np.testing.assert_array_equal(again.theta_hat, live.theta_hat[idx])
    assert "give a scenario or --from" in assert_one_line_error(rollobs("run", "paper_mu_split", "--from", str(path)))
    assert "give a scenario or --from" in assert_one_line_error(rollobs("run"))


def live_recording(tmp_path, scenario, drive, record=True):
    """Drive the dashboard's simulation thread (paused: stepped by hand), with recording
    on from the start unless ``record`` is False; the recording paths it wrote, in order."""
    from rollobs_app.dashboard.live import LiveRun

    def settle(run):
        return run.snapshot().recording

    paths = []
    with LiveRun(scenario, running=False, writer_factory=R.RrdWriter, record_dir=tmp_path / "rec") as run:
        run.record(record)
        drive(run, lambda: paths.append(settle(run)))
        paths.append(settle(run))
    return [p for i, p in enumerate(paths) if p not in paths[:i]]


@pytest.mark.integration
@pytest.mark.parametrize("from_start", [True, False], ids=["recording from t = 0", "recording from t = 0.25"])
def test_dashboard_slider_changes_resimulate_to_the_same_numbers(from_start, tmp_path, capsys):
    """A live run with slider changes mid-run (a drag of θ₁, two gains, one of them
    between recorded frames): its file re-simulates, and `run --from` re-runs it, to the
    very numbers recorded; also when recording starts after the first changes."""

    def drive(run, mark):
        run.step_once(150)
        for v in (1.5, 1.7, 2.0):  # a drag: the last value wins
            run.edit("friction.theta_1", v)
        run.edit("observer.q", 80.0)
        run.step_once(100)
        run.record(True)  # (already on when from_start)
        run.step_once(233)
        run.edit("observer.Gamma", [3000.0, 3000.0])  # at t = 0.483: not on a frame
        run.step_once(317)

    (path,) = live_recording(tmp_path, short(0.8, fine=True), drive, record=from_start)
    rec = R.read(path)
    assert [(e.t, e.key, e.value) for e in rec.events] == [
        (0.15, "friction.theta_1", 2.0),
        (0.15, "observer.q", 80.0),
        (0.483, "observer.Gamma", [3000.0, 3000.0]),
    ]
    assert rec.t[0] == (0.0 if from_start else 0.25) and rec.t[-1] == pytest.approx(0.8)
    assert len(rec.t) == (81 if from_start else 56)
    idx = np.round(rec.t / 1e-3).astype(int)
    again = R.resimulate(path)
    assert again.theta[151, 0] == 2.0 and again.theta[150, 0] == 1.2
    for key, value in rec.data.items():
        if key in ("z", "z_hat"):
            np.testing.assert_allclose(value, again.data[key][idx], rtol=2e-7, atol=1e-9, err_msg=key)
        else:
            np.testing.assert_array_equal(value, again.data[key][idx], err_msg=key)
    rrd2 = tmp_path / "again.rrd"
    assert main(["run", "--from", str(path), "--rrd", str(rrd2), "--quiet"]) == 0
    capsys.readouterr()
    np.testing.assert_array_equal(R.read(rrd2).theta_hat[round(rec.t[0] / 0.01) :], rec.theta_hat)


@pytest.mark.integration
def test_reset_and_scenario_switch_start_new_recordings(tmp_path):
    def drive(run, mark):
        run.step_once(200)
        mark()
        run.reset()
        run.step_once(100)
        mark()
        run.load(short(0.3, "record_rate = 50.0\n", fine=True).edit("meta.name", "other"))
        run.step_once(300)

    paths = live_recording(tmp_path, short(0.3, fine=True), drive)
    assert len(paths) == 3
    ids = [R.info(p).recording_id for p in paths]
    assert len(set(ids)) == 3
    ends = []
    for p in paths:
        out = subprocess.run([RERUN, "rrd", "verify", str(p)], capture_output=True, text=True, timeout=60)
        assert out.returncode == 0, out.stderr
        traj = R.read(p)
        assert traj.t[0] == 0.0 and np.all(np.diff(traj.t) > 0)  # sim_time never goes backwards
        ends.append(round(float(traj.t[-1]), 6))
    assert ends == [0.2, 0.1, 0.3]
    assert R.info(paths[2]).scenario.meta.name == "other" and R.info(paths[2]).properties["record_rate"] == 50.0


@pytest.mark.unit
def test_replay_truncated_warns_on_stderr(tmp_path, capsys):
    record(tmp_path / "full.rrd", short(fine=True), batch_frames=5)
    data = (tmp_path / "full.rrd").read_bytes()
    cut = tmp_path / "cut.rrd"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    assert main(["replay", str(cut), "--summary"]) == 0
    captured = capsys.readouterr()
    assert "rollobs: warning:" in captured.err and "cut short" in captured.err
    assert "summary from the recorded frames" in captured.out


@pytest.mark.integration
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["ctrl-c", "sigterm"])
def test_interrupt_finalises_the_file(sig, tmp_path):
    rrd = tmp_path / "int.rrd"
    proc = subprocess.Popen(
        [sys.executable, "-m", "rollobs_app", "run", "paper_mu_split", "--rrd", str(rrd), "--quiet"],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    # frames are on disk: the run is under way
    assert wait_for(lambda: rrd.exists() and rrd.stat().st_size >= 150_000, timeout=90.0, step=0.05)
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "recording finalised up to t =" in err and "Traceback" not in err
    verify = subprocess.run([RERUN, "rrd", "verify", str(rrd)], capture_output=True, text=True, timeout=60)
    assert verify.returncode == 0, verify.stderr
    with warnings.catch_warnings():
        warnings.simplefilter("error", R.RecordingTruncated)  # a finalised file is not truncated
        traj = R.read(rrd)
    assert traj.status == "interrupted" and 0.0 < traj.t[-1] < 10.0
    assert R.info(rrd).end["status"] == "interrupted"


@pytest.mark.unit
@pytest.mark.slow
def test_limits_of_the_paper_run(tmp_path, paper):
    """10 s paper run at 100 Hz: the file is at most 5 MB and recording adds at most
    25 % or 0.5 s (whichever is larger) to the run's CPU time (all threads). Medians of
    3 runs each, alternating, rerun imported before (the bench's in-process rows; the
    whole command with the import is in `rollobs bench --only recording`)."""

    def cpu(fn):
        t0 = time.process_time()
        fn()
        return time.process_time() - t0

    R.RrdWriter(tmp_path / "warm.rrd", paper).close()
    rrd = tmp_path / "paper.rrd"
    runs = [(cpu(lambda: simulate_scenario(paper)), cpu(lambda: record(rrd, paper))) for _ in range(3)]
    plain, recorded_ = (float(np.median(x)) for x in zip(*runs))
    size = rrd.stat().st_size
    print(f"\nplain {plain:.2f} s, recorded {recorded_:.2f} s CPU (medians of 3), file {size / 1e6:.2f} MB")
    assert size <= 5e6
    assert recorded_ - plain <= max(0.25 * plain, 0.5)
