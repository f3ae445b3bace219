"""Issue 6, recordings and the command line: interruption (SIGINT, SIGTERM, kill -9)
of `rollobs run --rrd`, damaged recordings given to `rollobs replay`, a full disk and
unwritable output paths, divergence. What a real process shows (a signal, a full disk)
runs the command in a subprocess, the rest in this process (tests/helpers.py); the
figures they give are in docs/reliability.md ("Recordings and the command line")."""

from __future__ import annotations

import os
import re
import signal
import struct
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT
from helpers import rollobs, rollobs_process, short, wait_for
from test_recording import RERUN, damaged, record

from rollobs_app.core.problem import Event
from rollobs_app.io import rrd as R
from rollobs_app.io.rrd import writer as W
from rollobs_app.scenario import load, simulate_scenario

pytestmark = pytest.mark.integration

PROMPT = 10.0  # [s] from the signal to the exit, on this loaded 2-core machine


def verify(path: Path) -> subprocess.CompletedProcess:
    return subprocess.run([RERUN, "rrd", "verify", str(path)], capture_output=True, text=True, timeout=120)


def one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


@pytest.fixture(scope="module")
def long_scenario(tmp_path_factory):
    """The paper run made 60 s long: still running when it is interrupted."""
    path = tmp_path_factory.mktemp("long") / "long.toml"
    path.write_text(load(ROOT / "scenarios" / "paper_mu_split.toml").edit("run.duration", 60.0).dumps())
    return path


def start_run(scenario: Path, rrd: Path, min_bytes: int = 400_000) -> subprocess.Popen:
    """`rollobs run SCENARIO --rrd RRD` in the background, once frames are on disk."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "rollobs_app", "run", str(scenario), "--rrd", str(rrd), "--quiet"],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert wait_for(
        lambda: proc.poll() is not None or (rrd.exists() and rrd.stat().st_size >= min_bytes), timeout=120.0, step=0.05
    )
    assert proc.poll() is None, proc.communicate()
    assert rrd.stat().st_size >= min_bytes
    return proc


def same_as_a_fresh_run(traj, scenario_path: Path) -> None:
    """The recorded frames are those of the run, up to the last one recorded."""
    sc = load(scenario_path).edit("run.duration", float(traj.t[-1]))
    live = simulate_scenario(sc)
    idx = np.round(traj.t / 1e-3).astype(int)
    for key in ("X", "X_hat", "theta_hat", "norm_err"):
        np.testing.assert_array_equal(traj.data[key], live.data[key][idx], err_msg=key)


# --- interruption ----------------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_signal_during_run_finalises_the_recording(sig, long_scenario, tmp_path):
    rrd = tmp_path / "int.rrd"
    proc = start_run(long_scenario, rrd)
    t0 = time.perf_counter()
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=60)
    latency = time.perf_counter() - t0
    print(f"\n{sig.name}: exit {latency:.2f} s after the signal, file {rrd.stat().st_size / 1e6:.2f} MB")
    assert proc.returncode == 130 and latency < PROMPT, err
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 2 and lines[1] == "rollobs: interrupted", err
    m = re.fullmatch(r"rollobs: recording finalised up to t = ([0-9.]+) s: (.*)", lines[0])
    assert m and Path(m.group(2)) == rrd, err
    assert verify(rrd).returncode == 0
    replay = rollobs_process("replay", rrd, "--summary")
    assert replay.returncode == 0 and replay.stderr == "", replay.stderr
    assert "status: interrupted" in replay.stdout
    with warnings.catch_warnings():
        warnings.simplefilter("error", R.RecordingTruncated)  # finalised: not "cut short"
        traj = R.read(rrd)
    assert traj.status == "interrupted"
    assert f"{traj.t[-1]:.4g}" == m.group(1)  # every frame up to the interruption is in the file
    np.testing.assert_allclose(np.diff(traj.t), 0.01, atol=1e-9)
    same_as_a_fresh_run(traj, long_scenario)


@pytest.mark.slow
def test_kill_9_replays_as_far_as_it_goes(long_scenario, tmp_path):
    rrd = tmp_path / "killed.rrd"
    proc = start_run(long_scenario, rrd)
    proc.kill()
    proc.communicate(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    assert verify(rrd).returncode != 0  # no footer
    replay = rollobs_process("replay", rrd, "--summary")
    assert replay.returncode == 0, replay.stderr
    warning = one_line(replay.stderr)
    m = re.fullmatch(
        r"rollobs: warning: .*killed\.rrd: recording cut short \(no footer\): read up to t = ([0-9.]+) s", warning
    )
    assert m, warning
    assert "summary from the recorded frames" in replay.stdout and "status: truncated" in replay.stdout
    with pytest.warns(R.RecordingTruncated):
        traj = R.read(rrd)
    assert f"{traj.t[-1]:.4g}" == m.group(1) and traj.t[-1] > 0.5
    same_as_a_fresh_run(traj, long_scenario)


# --- damaged recordings ------------------------------------------------------------------
_SCHEMA_FILES: dict[str, bytes] = {}  # repr(schema) → the file: made once (a process each)


def schema_file(path: Path, schema) -> Path:
    """A rollobs-like recording whose schema property is ``schema``."""
    if repr(schema) in _SCHEMA_FILES:
        path.write_bytes(_SCHEMA_FILES[repr(schema)])
        return path
    code = (
        f"import sys; sys.path.insert(0, {str(ROOT)!r})\n"
        "import rerun as rr\n"
        "from rollobs_app.scenario import loads\n"
        f"rec = rr.RecordingStream('rollobs', recording_id='schema')\n"
        f"rec.save({str(path)!r})\n"
        f"rec.send_property('rollobs', rr.AnyValues(schema={schema!r}, version='0.0.1', seed=0))\n"
        "rec.send_property('scenario', rr.AnyValues(toml=loads('[run]\\nduration = 0.1\\n').dumps()))\n"
        "rec.set_time('sim_time', duration=0.0)\n"
        "rec.log('norms', rr.Scalars([1.0, 2.0, 3.0]))\n"
        "rec.flush(); rec.disconnect()\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)  # one schema type per process
    _SCHEMA_FILES[repr(schema)] = path.read_bytes()
    return path


@pytest.fixture(scope="module")
def good(tmp_path_factory):
    path = tmp_path_factory.mktemp("good") / "good.rrd"
    record(path, short(fine=True), [Event(t=0.2, step=200, key="friction.theta_1", value=0.9)], batch_frames=5)
    return path


def message_starts(data: bytes) -> list[int]:
    """Where the messages of an RRD stream start (rerun 0.41 framing, as
    ``reader._scan_cut`` reads it: a 12-byte header, then u64 kind, u64 length, payload)."""
    off, starts = 12, []
    while off + 16 <= len(data):
        kind, length = struct.unpack_from("<QQ", data, off)
        starts.append(off)
        if kind == 0:
            break
        off += 16 + length
    return starts


def flipped(path: Path, good: Path, where: str) -> Path:
    """``good`` with 64 bytes flipped: at its head, at its tail (in the footer), or at the
    start of the payload of the chunks a third, half and two thirds into the file (the
    chunk's own header: a spot that always fails to decode, wherever the chunks fall;
    Rerun finds the chunks through the footer, so a flipped message header goes unseen)."""
    data = bytearray(good.read_bytes())
    starts = message_starts(bytes(data))
    chunks = [16 + max(o for o in starts if o <= len(data) * k // 6) for k in (2, 3, 4)]
    spots = {"head": [0], "chunks": chunks, "tail": [len(data) - 300]}
    for at in spots[where]:
        data[at : at + 64] = bytes(b ^ 0xA5 for b in data[at : at + 64])
    path.write_bytes(bytes(data))
    return path


def cut(path: Path, good: Path, fraction: float, minus: int = 0) -> Path:
    data = good.read_bytes()
    path.write_bytes(data[: int(fraction * len(data)) - minus])
    return path


# (what, how to make it, the one line it gives: refused on stderr, or a warning and a replay)
DAMAGED = [
    ("empty", lambda p, g: damaged("empty", p.parent, g), "refused", "not a Rerun recording"),
    ("text", lambda p, g: damaged("text", p.parent, g), "refused", "not a Rerun recording"),
    ("header bytes flipped", lambda p, g: flipped(p, g, "head"), "refused", "not a Rerun recording"),
    ("chunk bytes flipped", lambda p, g: flipped(p, g, "chunks"), "refused", "corrupt recording"),
    ("chunk bytes flipped (one spot)", lambda p, g: damaged("corrupt", p.parent, g), "refused", "corrupt recording"),
    ("footer bytes flipped", lambda p, g: flipped(p, g, "tail"), "refused", "corrupt recording"),
    (
        "truncated to 5 % (in the blueprint)",
        lambda p, g: cut(p, g, 0.05),
        "refused",
        "recording cut short (no footer) before its first frame: nothing to replay",
    ),
    (
        "truncated to 60 %",
        lambda p, g: cut(p, g, 0.6),
        "warned",
        "recording cut short (no footer): read up to t = 0.34 s",
    ),
    (
        "truncated to 95 % (in the footer)",
        lambda p, g: cut(p, g, 0.95),
        "warned",
        "recording cut short (no footer): read up to t = 0.5 s",
    ),
    (
        "last byte missing",
        lambda p, g: cut(p, g, 1.0, minus=1),
        "warned",
        "recording cut short (no footer): read up to t = 0.5 s",
    ),
    (
        "foreign application",
        lambda p, g: damaged("other_app", p.parent, g),
        "refused",
        "a recording of the application 'other_app', not of rollobs",
    ),
    ("no sim_time", lambda p, g: damaged("no_sim_time", p.parent, g), "refused", "has no sim_time timeline"),
    ("no rollobs properties", lambda p, g: damaged("no_properties", p.parent, g), "refused", "not a rollobs recording"),
    (
        "newer schema 99",
        lambda p, g: schema_file(p, 99),
        "refused",
        "written by a newer rollobs (recording schema 99); this one reads schemas up to 1",
    ),
    ("unknown schema 0", lambda p, g: schema_file(p, 0), "refused", "unknown recording schema 0"),
    (
        "schema not a number",
        lambda p, g: schema_file(p, "x"),
        "refused",
        "recording schema 'x' is not a version number",
    ),
]


@pytest.mark.parametrize("what, make, outcome, message", DAMAGED, ids=[d[0] for d in DAMAGED])
def test_damaged_recordings_through_rollobs_replay(what, make, outcome, message, good, tmp_path):
    path = make(tmp_path / "bad.rrd", good)
    t0 = time.perf_counter()
    out = rollobs("replay", path, "--summary")
    took = time.perf_counter() - t0
    line = one_line(out.stderr)
    assert str(path) in line and message in line, line
    if outcome == "refused":
        assert out.returncode == 2 and line.startswith("rollobs: error: ") and out.stdout == ""
    else:
        assert out.returncode == 0 and line.startswith("rollobs: warning: ")
        assert "frames at 100 Hz" in out.stdout and "status: truncated" in out.stdout
    print(f"\n{what}: {outcome} in {took:.2f} s: {line}")


@pytest.fixture(scope="module")
def dashboard():
    from rollobs_app.bench.browser import free_port
    from rollobs_app.dashboard.app import Dashboard

    d = Dashboard("paper_mu_split", port=free_port(), running=False)
    yield d
    d.stop()


@pytest.mark.parametrize("what, make, outcome, message", DAMAGED, ids=[d[0] for d in DAMAGED])
def test_damaged_recordings_through_the_dashboard_upload(what, make, outcome, message, good, tmp_path, dashboard):
    """The same files uploaded to the dashboard (what its upload callback hands on):
    refused in one line naming the user's file, or replayed as far as they go and
    marked cut short; the live run is unharmed either way."""
    content = make(tmp_path / "bad.rrd", good).read_bytes()
    dashboard.playback = None
    if outcome == "refused":
        with pytest.raises(ValueError) as e:
            dashboard.open_recording(content, "upload.rrd")
        line = str(e.value)
        assert "\n" not in line and line.startswith("upload.rrd") and message in line, line
        assert str(tmp_path) not in line and str(dashboard.tmp_dir) not in line
        assert dashboard.playback is None
    else:
        dashboard.open_recording(content, "upload.rrd")
        traj = dashboard.playback.traj
        assert traj.status == "truncated" and message in traj.message
    assert list(dashboard.tmp_dir.glob("upload-*")) == []
    assert dashboard.live.latest.status == "running"


# --- a full disk, an unwritable path -------------------------------------------------------
@pytest.fixture
def small_fs(tmp_path):
    """A 1 MB tmpfs (the paper run's file is about 2.3 MB)."""
    mnt = tmp_path / "small"
    mnt.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(mnt)], capture_output=True).returncode:
        pytest.skip("mounting a tmpfs is not permitted here (test_disk_full_simulated covers the logic)")
    yield mnt
    subprocess.run(["umount", "-l", str(mnt)], check=True)


@pytest.fixture(scope="module")
def plain_export(tmp_path_factory):
    """The paper run's CSV export without recording: what an unharmed run writes."""
    csv = tmp_path_factory.mktemp("plain") / "plain.csv"
    out = rollobs_process("run", "paper_mu_split", "--export", csv, "--quiet")
    assert out.returncode == 0, out.stderr
    return csv, out.stdout


@pytest.mark.slow
def test_disk_full_stops_the_recording_not_the_run(small_fs, plain_export, tmp_path):
    rrd, csv = small_fs / "out.rrd", tmp_path / "out.csv"
    out = rollobs_process("run", "paper_mu_split", "--rrd", rrd, "--export", csv, "--quiet")
    line = one_line(out.stderr)
    assert out.returncode == 2, out.stderr
    m = re.fullmatch(
        rf"rollobs: error: {re.escape(str(rrd))}: disk nearly full \(\d+ kB free on .*\): recording "
        r"stopped at t = ([0-9.]+) s, the file is complete up to there; the run went on unrecorded",
        line,
    )
    assert m, line
    # the simulation is unharmed: its summary and its export are those of a run without recording
    assert out.stdout == plain_export[1]
    assert csv.read_text() == plain_export[0].read_text()
    # the recording holds the run up to the stop and is a finished file
    assert verify(rrd).returncode == 0
    traj = R.read(rrd)
    assert traj.status == "stopped" and f"{traj.t[-1]:.4g}" == m.group(1) and 1.0 < traj.t[-1] < 10.0
    replay = rollobs_process("replay", rrd, "--summary")
    assert replay.returncode == 0 and "status: stopped (disk nearly full" in replay.stdout


RACE = """
import sys
sys.path.insert(0, {root!r})
from rollobs_app import cli
from rollobs_app.io.rrd import writer as R
R._free_bytes = lambda d: None  # free space unknown: the failure shows only when Rerun's writer stops
sys.exit(cli.main(["run", "paper_mu_split", "--rrd", {rrd!r}, "--quiet"]))
"""


@pytest.mark.slow
def test_disk_full_found_by_rerun_is_one_line(small_fs, plain_export):
    rrd = small_fs / "race.rrd"
    out = subprocess.run(
        [sys.executable, "-c", RACE.format(root=str(ROOT), rrd=str(rrd))],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=ROOT,
    )
    line = one_line(out.stderr)  # Rerun's own log lines about it are silenced
    assert out.returncode == 2 and line.startswith(f"rollobs: error: {rrd}: cannot write: "), line
    assert "the file ends early without footer (replay reads it as far as it goes); the run went on" in line
    assert out.stdout == plain_export[1]
    replay = rollobs_process("replay", rrd, "--summary")
    assert replay.returncode == 0 and "cut short (no footer)" in replay.stderr


def test_disk_full_simulated(tmp_path, monkeypatch):
    """Without a small file system: free space that runs out in the middle of a run."""
    free = iter([10**9] * 3)
    monkeypatch.setattr(W, "_free_bytes", lambda d: next(free, 1000))
    sc = short(1.0, fine=True)
    path = tmp_path / "x.rrd"
    w = R.RrdWriter(path, sc, batch_frames=10)  # the start check and two batches fit, then 1 kB is left
    traj = simulate_scenario(sc, sinks=[w])
    assert traj.status == "finished" and traj.t[-1] == 1.0  # the run went on
    with pytest.raises(R.RecordingError, match=r"disk nearly full \(1 kB free .*stopped at t = 0.19 s"):
        w.close()
    assert w.dropped == 101 - 20
    assert verify(path).returncode == 0
    rec = R.read(path)
    assert rec.status == "stopped" and rec.t[-1] == pytest.approx(0.19) and len(rec.t) == 20


def test_too_little_space_to_start_is_refused(tmp_path, monkeypatch):
    monkeypatch.setattr(W, "_free_bytes", lambda d: 100_000)
    with pytest.raises(
        R.RecordingError,
        match=r"cannot write: only 100 kB free on .* \(a recording needs at least "
        r"256 kB\)",
    ):
        R.RrdWriter(tmp_path / "x.rrd", short(fine=True))


def read_only_dir(tmp_path: Path) -> Path | None:
    ro = tmp_path / "ro"
    ro.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1m,ro", "tmpfs", str(ro)], capture_output=True).returncode:
        if os.geteuid() == 0:
            return None
        ro.chmod(0o500)
    return ro


@pytest.mark.parametrize(
    "where, message",
    [
        ("missing/out.rrd", "cannot write: directory {p}/missing does not exist"),
        ("", "is a directory"),
        ("file.txt/out.rrd", "cannot write: directory {p}/file.txt does not exist"),
        ("ro/out.rrd", "cannot write: "),
    ],
    ids=["missing directory", "a directory", "under a file", "read-only"],
)
def test_unwritable_output_path_is_one_line(where, message, tmp_path):
    (tmp_path / "file.txt").write_text("x")
    if where.startswith("ro/"):
        ro = read_only_dir(tmp_path)
        if ro is None:
            pytest.skip("no read-only file system for root here")
    target = tmp_path / where if where else tmp_path
    try:
        out = rollobs("run", "paper_mu_split", "--rrd", target, "--quiet")
    finally:
        if where.startswith("ro/"):
            subprocess.run(["umount", "-l", str(tmp_path / "ro")], capture_output=True)
    line = one_line(out.stderr)
    assert out.returncode == 2 and line.startswith(f"rollobs: error: {target}: ") and out.stdout == ""
    assert message.format(p=tmp_path) in line, line


# --- divergence -------------------------------------------------------------------------------
DIVERGE = """[meta]
name = "diverge"
[run]
duration = 2.0
[observer]
Gamma = [1e11, 1e11]
psi = 0.01
"""


def check_diverged(out, rrd: Path, after: float = 0.0):
    assert out.returncode == 1, out.stderr
    m = re.match(r"status: diverged \(diverged at t = ([0-9.e-]+) s\), t = ([0-9.e-]+) s", out.stdout)
    assert m, out.stdout
    t_div = float(m.group(1))
    assert after < t_div < 2.0
    assert verify(rrd).returncode == 0
    traj = R.read(rrd)
    assert traj.status == "diverged" and traj.message == f"diverged at t = {t_div:.6g} s"
    assert traj.t[-1] <= t_div and len(traj.t) >= round(after * 100)
    for key in ("X", "X_hat", "theta_hat"):
        assert np.all(np.isfinite(traj.data[key])), key  # the last state kept is finite
    replay = rollobs("replay", rrd, "--summary")
    assert replay.returncode == 0 and f"status: diverged (diverged at t = {m.group(1)} s)" in replay.stdout
    return traj


def test_divergence_stops_with_the_recording_up_to_it(tmp_path):
    scen = tmp_path / "diverge.toml"
    scen.write_text(DIVERGE)
    rrd = tmp_path / "d.rrd"
    check_diverged(rollobs("run", scen, "--rrd", rrd, "--quiet"), rrd)


def test_divergence_after_a_change_mid_run(tmp_path):
    """A recording whose θ₁ was set absurdly high (10⁴) at t = 0.3 s, as a dashboard
    slider would: the implicit observer survives any gain change after the start
    transient, this one diverges. `run --from` re-runs it, diverges after the change and
    keeps everything recorded before (the same numbers as the source recording)."""
    change = [Event(t=0.3, step=300, key="friction.theta_1", value=1e4)]
    src = tmp_path / "src.rrd"
    record(src, short(1.0, fine=True), change)
    rrd = tmp_path / "again.rrd"
    traj = check_diverged(rollobs("run", "--from", src, "--rrd", rrd, "--quiet"), rrd, after=0.3)
    assert traj.events == change and R.read(src).status == "diverged"
    n = np.searchsorted(traj.t, 0.3) + 1
    np.testing.assert_array_equal(traj.theta_hat[:n], R.read(src).theta_hat[:n])
