"""Faults and load on the dashboard server (issue 6, "Faults" and "Load").

* divergence in the browser: gains chosen to diverge; the page says "diverged at
  t = …", the last state stays finite, the recording holds every frame up to there,
  reset recovers;
* SIGINT and SIGTERM to `rollobs serve --record DIR` (a subprocess): the process
  exits by itself, the port is free, the .rrd passes `rerun rrd verify` and replays up
  to the interruption;
* slow (``-m slow``; docs/reliability.md has the figures of the last run):
  ten Chromium contexts plus lightweight websocket clients on one server for 60 s;
  a slider storm (50 updates/s from several clients for 60 s); the soak (one hour of
  simulated time at the fastest playback with recording on).

CPU is read from /proc beside wall time: the machine has 2 shared cores and other
sessions' tests run on it. Run the slow ones with
``/work/venv/bin/python -m pytest -m slow tests/test_load.py -s`` (``-s`` prints the
figures); ``ROLLOBS_SOAK_SIM_SECONDS`` shortens the soak.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from helpers import rollobs
from helpers import wait_for as wait_until

from rollobs_app import scenario as sc
from rollobs_app.bench import browser as chromium
from rollobs_app.bench.browser import free_port, port_is_free
from rollobs_app.bench.load import WireClient, descendants, proc_cpu, proc_rss, proc_threads
from rollobs_app.dashboard.app import Dashboard
from rollobs_app.dashboard.guard import uuid_of

ROOT = Path(__file__).resolve().parent.parent
RERUN = Path(sys.executable).with_name("rerun")
STATUS_T = re.compile(r"t = (-?[0-9.]+) s")
MB = 1e6


class Served:
    """`rollobs serve ARGS` in a subprocess, up once it prints its URL. ``own_session``:
    in a session of its own, as when started from its own terminal (Linux then shares
    the CPU between sessions first, between threads second: sched_autogroup)."""

    def __init__(self, *args: str, own_session: bool = False) -> None:
        self.port = free_port()
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "rollobs_app", "serve", "--port", str(self.port), *args],
            cwd=ROOT,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            start_new_session=own_session,
        )
        self.head = []
        for line in self.proc.stdout:
            self.head.append(line)
            if line.startswith("rollobs dashboard: http"):
                break
        else:
            raise RuntimeError(f"rollobs serve did not start: {self.proc.stderr.read()}")
        self.url = f"http://127.0.0.1:{self.port}"

    def interrupt(self, sig: int, timeout: float = 60.0) -> tuple[int, str, str, float]:
        """Send ``sig``; (exit status, stdout, stderr, seconds until it exited)."""
        t0 = time.perf_counter()
        self.proc.send_signal(sig)
        out, err = self.proc.communicate(timeout=timeout)
        return self.proc.returncode, "".join(self.head) + out, err, time.perf_counter() - t0

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.communicate()


def shown_t(wire: WireClient, status_uuid: str) -> float | None:
    """Simulated time in the status line the client was last sent."""
    m = STATUS_T.search(wire.content(status_uuid) or "")
    return float(m.group(1)) if m else None


def status_uuid(wire: WireClient) -> str:
    """The status markdown: the one whose text starts with a heading holding t = …"""

    def find():
        for u in list(wire.props):
            c = str(wire.content(u) or "")
            if c.startswith("###") and STATUS_T.search(c):
                return u
        return None

    assert wire.wait(lambda: find() is not None, timeout=60.0), "no status line"
    return find()


def speed_uuid(wire: WireClient) -> str:
    """The live run's speed slider (not the one in the Playback folder)."""
    playback = wire.labels.get("Playback")
    for u, p in list(wire.props.items()):
        if str(p.get("label", "")).lower().startswith("speed") and "max" in p and wire.container.get(u) != playback:
            return u
    raise AssertionError(f"no speed slider among {list(wire.labels)}")


# --- divergence ----------------------------------------------------------------------------
@pytest.mark.integration
def test_divergence_is_shown_keeps_the_recording_and_reset_recovers(tmp_path):
    """Γ = 10^10.5 from t = 0 (paper scenario; it diverges within a few ms), sent as the
    slider sends it, with recording on at 1 kHz: every client is sent "Diverged · t = …"
    and the message; the last state stays finite and paused; the file holds every
    frame up to the last finite one; reset (then Run) runs again into a new file.
    (tests/test_dashboard.py sees the message in Chromium.)"""
    from rollobs_app.io import rrd as recording

    paper = sc.load(sc.resolve("paper_mu_split")).edit("run.record_rate", 1000.0)
    d = Dashboard(paper, name="paper_mu_split", port=free_port(), running=False, record_dir=tmp_path / "rec").start()
    try:
        with WireClient(d.url) as w:
            # after the first frame: it puts every control to the run's settings (a value
            # that arrives while that happens can be overwritten: docs/reliability.md, "Browser input")
            assert w.wait(lambda: d.frames >= 1, timeout=60.0)
            w.update(uuid_of(d.record_cb), value=True)
            w.update(uuid_of(d.gamma.handle), value=10.5)
            assert wait_until(
                lambda: (
                    d.live.latest.recording is not None
                    and d.live.latest.scenario.observer.Gamma[0] == pytest.approx(10**10.5)
                ),
                timeout=10.0,
            )
            rec = d.live.latest.recording
            w.update(uuid_of(d.run_buttons), value="Run")
            assert wait_until(lambda: d.live.latest.status == "diverged", timeout=60.0)
            snap = d.live.latest
            assert snap.message.startswith("diverged at t = ") and not snap.running
            for a in (snap.window[:, snap.known], snap.row[snap.known], snap.z, snap.z_hat, snap.path):
                assert np.all(np.isfinite(a))
            t_div = float(STATUS_T.search(snap.message).group(1))
            assert 0 < snap.t <= t_div
            su = uuid_of(d.status_md)
            assert w.wait(lambda: "Diverged" in (w.content(su) or ""), timeout=60.0)
            assert snap.message in w.content(su) and "Reset" in w.content(su)
            assert w.wait(lambda: any("diverged" in title.lower() for title, _ in w.notifications), timeout=60.0)
            assert [d.live.snapshot().t for _ in range(3)] == [snap.t] * 3  # stays paused

            w.click(uuid_of(d.reset_btn))
            w.update(uuid_of(d.run_buttons), value="Run")
            assert wait_until(lambda: d.live.latest.status == "running" and d.live.latest.t > 0.2, timeout=60.0)
            assert w.wait(lambda: "real time" in (w.content(su) or ""), timeout=60.0)
            assert d.live.latest.scenario.observer.Gamma == paper.observer.Gamma
            assert d.live.latest.recording not in (None, rec)  # a reset starts a new file
            assert d.live.latest.last_recording == rec
    finally:
        d.stop()
    traj = recording.read(rec)
    assert traj.status == "diverged"
    assert traj.t[0] == 0.0 and traj.t[-1] == pytest.approx(snap.t)  # every frame up to the last finite
    assert np.allclose(np.diff(traj.t), 1e-3) and len(traj.t) == round(snap.t * 1000) + 1
    for key in ("X", "X_hat", "theta_hat"):
        assert np.all(np.isfinite(traj.data[key]))
    assert [e.key for e in traj.events] == ["observer.Gamma"]
    assert subprocess.run([str(RERUN), "rrd", "verify", rec], capture_output=True).returncode == 0
    print(
        f"\ndivergence: {snap.message}; last finite state t = {snap.t:.3f} s; file: {len(traj.t)} frames "
        f"t = {traj.t[0]:.3f}–{traj.t[-1]:.3f} s, status {traj.status}, verifies"
    )


# --- interruption of rollobs serve --record ------------------------------------------------
@pytest.mark.integration
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_serve_interrupted_while_recording(tmp_path, sig):
    """The process ends by itself (all threads), frees its port; the file verifies
    and replays to where the run was when the signal came."""
    out_dir = tmp_path / "rec"
    s = Served("--record", str(out_dir))
    try:
        with WireClient(s.url) as w:
            su = status_uuid(w)
            assert w.wait(lambda: (shown_t(w, su) or 0) > 1.5, timeout=60.0)
            assert proc_threads(s.proc.pid) >= 3  # the simulation, the UI loop, viser's
            t_seen = shown_t(w, su)
            rc, out, err, took = s.interrupt(sig)
    finally:
        s.kill()
    assert rc == 0, err
    assert "rollobs: stopping" in out and "Traceback" not in err
    assert took < 15.0
    assert port_is_free(s.port)
    files = sorted(out_dir.glob("*.rrd"))
    assert len(files) == 1
    v = subprocess.run([str(RERUN), "rrd", "verify", str(files[0])], capture_output=True, text=True)
    assert v.returncode == 0, v.stdout + v.stderr
    r = rollobs("replay", files[0], "--summary")
    assert r.returncode == 0 and "warning" not in r.stderr, r.stderr
    m = re.search(r"t = ([0-9.]+) to ([0-9.]+) s", r.stdout)
    assert m and float(m.group(1)) == 0.0
    t_end = float(m.group(2))
    assert t_seen - 0.05 <= t_end <= t_seen + took * 1.0 + 0.5, (t_seen, t_end)
    # every frame from 0 to the end at the recording rate
    frames = re.search(r": (\d+) frames at 100 Hz", r.stdout).group(1)
    print(
        f"\n{sig.name}: shown t = {t_seen:.2f} s, exit {rc} after {took:.2f} s, "
        f"file {files[0].stat().st_size / MB:.2f} MB verifies, replays t = 0 to {t_end:.2f} s ({frames} frames)"
    )
    assert frames == str(round(t_end * 100) + 1)


# --- soak ------------------------------------------------------------------------------------
SOAK_SIM_SECONDS = float(os.environ.get("ROLLOBS_SOAK_SIM_SECONDS", "3600"))


def _fit_slope(x: np.ndarray, y: np.ndarray) -> float:
    return float(np.polyfit(x, y, 1)[0])


@pytest.mark.integration
@pytest.mark.slow
def test_soak_memory_stays_flat_and_the_recording_grows_linearly(tmp_path):
    """One hour of simulated time (ROLLOBS_SOAK_SIM_SECONDS) at the fastest playback
    (10× asked) of `rollobs serve --record DIR`, one viewer connected. The server's RSS
    from the 5th simulated minute on grows by less than 32 MB; the .rrd grows at the
    rate of a 30 s recording of the same scenario written as the server writes it
    (RECORD_BATCH frames or RECORD_SECONDS per call; larger calls compress better) (±15 %), as fast in
    the second half as in the first (±10 %). The figures are printed (-s)."""
    from rollobs_app.dashboard.live import RECORD_BATCH, RECORD_SECONDS
    from rollobs_app.io.rrd import RrdWriter
    from rollobs_app.scenario import simulate_scenario

    ref_scenario = sc.load(sc.resolve("paper_mu_split")).edit("run.duration", 30.0)
    ref = tmp_path / "ref.rrd"
    with RrdWriter(ref, ref_scenario, batch_frames=RECORD_BATCH, batch_seconds=RECORD_SECONDS) as writer:
        simulate_scenario(ref_scenario, sinks=[writer])
        writer.close()
    expected = ref.stat().st_size / MB / 0.5  # MB per simulated minute

    out_dir = tmp_path / "rec"
    s = Served("--record", str(out_dir))
    samples = []  # (wall s, server CPU s, RSS MB, simulated s, .rrd MB)
    try:
        with WireClient(s.url) as w:
            su = status_uuid(w)
            w.update(speed_uuid(w), value=1.0)  # log₁₀ 10: the fastest
            w0, c0 = time.perf_counter(), proc_cpu(s.proc.pid)
            budget = 2.0 * SOAK_SIM_SECONDS  # on a loaded machine even 10× asked may run below 1×
            while True:
                time.sleep(5.0)
                t = shown_t(w, su) or 0.0
                files = list(out_dir.glob("*.rrd"))
                size = files[0].stat().st_size / MB if files else 0.0
                samples.append(
                    (time.perf_counter() - w0, proc_cpu(s.proc.pid) - c0, proc_rss(s.proc.pid) / MB, t, size)
                )
                if len(samples) % 12 == 0:  # a progress line a minute (kept if the run is cut short)
                    print(
                        "soak sample: wall {:.0f} s, CPU {:.0f} s, RSS {:.1f} MB, t {:.0f} s, rrd {:.1f} MB".format(
                            *samples[-1]
                        ),
                        flush=True,
                    )
                if t >= SOAK_SIM_SECONDS:
                    break
                assert time.perf_counter() - w0 < budget, f"only t = {t:.0f} s simulated in {budget:.0f} s"
                assert s.proc.poll() is None, s.proc.stderr.read()
            rc, out, err, took = s.interrupt(signal.SIGINT)
    finally:
        s.kill()
    a = np.array(samples)
    wall, cpu, rss, t, size = a.T
    warm = t >= min(300.0, SOAK_SIM_SECONDS / 6)
    growth = rss[-1] - rss[warm][0]
    after = t >= 60.0
    slope = _fit_slope(t[after] / 60.0, size[after])
    mid = np.median(t[after])
    first, second = (_fit_slope(t[m] / 60.0, size[m]) for m in (after & (t <= mid), t > mid))
    files = sorted(out_dir.glob("*.rrd"))
    final_mb = files[0].stat().st_size / MB
    v = subprocess.run([str(RERUN), "rrd", "verify", str(files[0])], capture_output=True, text=True)
    print(
        f"\nsoak: {t[-1]:.0f} s simulated in {wall[-1]:.0f} s wall ({t[-1] / wall[-1]:.2f}× real time, asked 10×); "
        f"server CPU {cpu[-1]:.0f} s ({cpu[-1] / wall[-1]:.2f} of a core); load average {os.getloadavg()}"
    )
    print(
        f"soak: RSS {rss[0]:.1f} MB at t = {t[0]:.0f} s, {rss[warm][0]:.1f} MB at t = {t[warm][0]:.0f} s, "
        f"{rss[-1]:.1f} MB at t = {t[-1]:.0f} s (max {rss.max():.1f}): growth {growth:+.1f} MB after warm-up"
    )
    print(
        f"soak: .rrd {final_mb:.1f} MB; {slope:.2f} MB per simulated minute (first half {first:.2f}, "
        f"second half {second:.2f}); expected {expected:.2f} (a 30 s recording written as the server writes); "
        f"stop took {took:.2f} s; verify rc {v.returncode}"
    )
    assert rc == 0 and "Traceback" not in err, err
    assert v.returncode == 0, v.stdout + v.stderr
    assert growth < 32.0
    assert abs(slope / expected - 1) <= 0.15
    assert abs(second / first - 1) <= 0.10


@pytest.mark.integration
def test_a_failed_ui_frame_is_reported_once_and_sent_again(tmp_path, capfd):
    """A UI frame that raises is reported once per kind on stderr (viser's known race
    of its message buffer with its event loop in one line, anything else with its
    traceback), the server keeps serving, and the snapshot that failed is sent again."""
    d = Dashboard("paper_mu_split", port=free_port(), running=False, record_dir=tmp_path / "rec").start()
    real = d.show
    fails = [RuntimeError("deque mutated during iteration"), ValueError("boom"), ValueError("boom")]
    failed, shown = [], []

    def show(snap):
        if fails:
            failed.append(snap.version)
            raise fails.pop(0)
        shown.append(snap.version)
        real(snap)

    d.show = show
    try:
        with WireClient(d.url, decode=False):
            assert wait_until(lambda: shown, timeout=60.0)
    finally:
        d.stop()
    err = capfd.readouterr().err
    assert failed == [shown[0]] * 3  # a paused run: the one snapshot, until it went out
    assert err.count("raced with viser's event loop (RuntimeError: deque mutated during iteration)") == 1
    assert err.count("Traceback") == 1 and err.count("UI frame failed: ValueError: boom") == 1


@pytest.mark.integration
def test_quick_updates_from_two_clients_keep_their_order(tmp_path):
    """Two clients each send 300 strictly increasing values to one slider of their own
    and interleave on a shared one, as fast as the socket takes them (viser runs the
    callbacks on 32 threads): per client, the edits the run applies are in the order
    sent, and each slider ends at the value its client sent last."""
    d = Dashboard("paper_mu_split", port=free_port(), record_dir=tmp_path / "rec").start()
    n = 300
    a, b = np.linspace(0.5, 3.5, n), np.linspace(0.6, 1.4, n)
    qa, qb = 1.0 + np.arange(n) * 1e-3, 2.5 + np.arange(n) * 1e-3  # log₁₀ q
    try:
        with WireClient(d.url, decode=False) as ca, WireClient(d.url, decode=False) as cb:
            assert wait_until(lambda: len(d.server.get_clients()) == 2 and d.frames >= 1, timeout=60.0)
            for i in range(n):
                ca.update(uuid_of(d.theta[0]), value=float(a[i]))
                cb.update(uuid_of(d.vx_ratio), value=float(b[i]))
                ca.update(uuid_of(d.q.handle), value=float(qa[i]))
                cb.update(uuid_of(d.q.handle), value=float(qb[i]))
            assert wait_until(
                lambda: (
                    d.live.latest.scenario.friction.theta_1[-1][1] == a[-1]
                    and d.live.latest.scenario.observer.vx_hat_ratio == b[-1]
                ),
                timeout=10.0,
            )
            assert wait_until(
                lambda: d.live.latest.scenario.observer.q in (pytest.approx(10 ** qa[-1]), pytest.approx(10 ** qb[-1]))
            )
            events = d.live.request(lambda r: list(r.events))
    finally:
        d.stop()
    for key, sent in (("friction.theta_1", a), ("observer.vx_hat_ratio", b)):
        got = np.array([e.value for e in events if e.key == key])
        idx = np.searchsorted(sent, got)
        assert np.all(sent[idx] == got) and np.all(np.diff(idx) >= 0) and got[-1] == sent[-1], key
    q = np.log10([e.value for e in events if e.key == "observer.q"])
    for sent in (qa, qb):
        mine = q[(q >= sent[0] - 1e-9) & (q <= sent[-1] + 1e-9)]
        assert np.all(np.diff(np.searchsorted(sent, mine - 1e-9)) >= 0)
    assert d.live.latest.scenario.observer.q in (pytest.approx(10 ** qa[-1]), pytest.approx(10 ** qb[-1]))


# --- slider storm ------------------------------------------------------------------------------
STORM_SECONDS = float(os.environ.get("ROLLOBS_STORM_SECONDS", "60"))
STORM_RATE = 50.0  # updates per second per client


@pytest.mark.integration
@pytest.mark.slow
def test_slider_storm_loses_and_reorders_nothing(tmp_path):
    """Four clients send 50 updates/s each for 60 s (ROLLOBS_STORM_SECONDS), every other
    one to a slider of their own (θ1, θ2, v̂x/vx, Y1 noise: strictly increasing values)
    and every other to one they share (q). The run never stalls; each own slider ends
    at its client's last value; the edits the run applied are, per client, in the order
    sent; the shared slider ends at the value sent last; a new client is served."""
    d = Dashboard("paper_mu_split", port=free_port(), record_dir=tmp_path / "rec").start()
    own = [
        (d.theta[0], "friction.theta_1", 0.2, 3.9),
        (d.theta[1], "friction.theta_2", 0.2, 3.9),
        (d.vx_ratio, "observer.vx_hat_ratio", 0.6, 1.4),
        (d.noise1, "sensors.noise_Y1", 0.0, 0.4),
    ]
    n = int(STORM_SECONDS * STORM_RATE / 2)  # messages per client and slider
    sent = {k: np.linspace(lo, hi, n) for k, (_, _, lo, hi) in enumerate(own)}
    shared = {k: 1.0 + 0.6 * k + np.arange(n) * (0.5 / n) for k in range(len(own))}  # log₁₀ q, distinct per client
    errors: list[str] = []
    clients = [WireClient(d.url, decode=False).start() for _ in own]
    try:
        assert wait_until(lambda: len(d.server.get_clients()) == len(own) and d.frames >= 1, timeout=60.0)

        def storm(k: int) -> None:
            c, u_own, u_q = clients[k], uuid_of(own[k][0]), uuid_of(d.q.handle)
            t0 = time.perf_counter()
            try:
                for i in range(n):
                    c.update(u_own, value=float(sent[k][i]))
                    c.update(u_q, value=float(shared[k][i]))
                    lag = t0 + (i + 1) * 2 / STORM_RATE - time.perf_counter()
                    if lag > 0:
                        time.sleep(lag)
            except Exception as e:
                errors.append(f"client {k}: {type(e).__name__}: {e}")

        import threading

        threads = [threading.Thread(target=storm, args=(k,)) for k in range(len(own))]
        w0, c0, t_sim0 = time.perf_counter(), time.process_time(), d.live.latest.t
        for th in threads:
            th.start()
        progress, stall = [], 0.0
        while any(th.is_alive() for th in threads):
            t_before, f_before = d.live.latest.t, d.frames
            time.sleep(1.0)
            progress.append((d.live.latest.t - t_before, d.frames - f_before))
            if progress[-1][0] <= 0 or progress[-1][1] <= 0:
                stall += 1.0
        for th in threads:
            th.join()
        wall, cpu = time.perf_counter() - w0, time.process_time() - c0
        assert not errors, errors
        last_q = 2.9  # the value sent last, after the storm, by client 0
        clients[0].update(uuid_of(d.q.handle), value=last_q)
        sc_final = None

        def settled():
            nonlocal sc_final
            sc_final = d.live.latest.scenario
            return sc_final.observer.q == pytest.approx(10**last_q)

        assert wait_until(settled, timeout=60.0)
        time.sleep(0.5)
        sc_final = d.live.latest.scenario
        events = d.live.request(lambda r: list(r.events))
        with WireClient(d.url) as late:
            assert late.wait(lambda: "real time" in str(late.content(uuid_of(d.status_md))), timeout=60.0)
        assert d.live.alive and d.live.latest.status == "running"
    finally:
        for c in clients:
            c.close()
        t0 = time.perf_counter()
        d.stop()
        stop_took = time.perf_counter() - t0
    assert stop_took < 6.0
    assert d.guard.refused == 0 and d.live.rejections == 0
    applied = {
        key: [e.value[0] if isinstance(e.value, (list, tuple)) else e.value for e in events if e.key == key]
        for _, key, _, _ in own
    }
    print(
        f"\nstorm: {len(own)} clients × {2 * n} updates in {wall:.1f} s ({2 * n * len(own) / wall:.0f}/s in all); "
        f"simulated {d.live.latest.t - t_sim0:.1f} s ({(sum(p[0] for p in progress)) / len(progress):.2f}× real "
        f"time), UI {sum(p[1] for p in progress) / len(progress):.1f} frames/s; {len(events)} edits applied "
        f"({', '.join(f'{k.split(chr(46))[-1]}: {len(v)}' for k, v in applied.items())}, "
        f"q: {sum(e.key == 'observer.q' for e in events)}); process CPU {cpu:.0f} s; stop {stop_took:.2f} s; "
        f"load average {os.getloadavg()}"
    )
    assert stall <= 1.0, progress  # never a second without simulated time and UI frames
    finals = (
        sc_final.friction.theta_1[-1][1],
        sc_final.friction.theta_2[-1][1],
        sc_final.observer.vx_hat_ratio,
        sc_final.sensors.noise_Y1[0],
    )
    for k, (_, key, _, _) in enumerate(own):
        assert finals[k] == sent[k][-1], key  # the final value wins
        idx = np.searchsorted(sent[k], applied[key])
        assert np.all(sent[k][np.minimum(idx, n - 1)] == applied[key]), key  # only values that were sent
        assert np.all(np.diff(idx) >= 0), key  # in the order sent (a value read by two callbacks is applied twice)
        assert applied[key][-1] == sent[k][-1]
    q_applied = [np.log10(e.value) for e in events if e.key == "observer.q"]
    assert q_applied[-1] == pytest.approx(last_q)
    for k in range(len(own)):
        mine = [v for v in q_applied[:-1] if shared[k][0] - 1e-9 <= v <= shared[k][-1] + 1e-9]
        idx = np.searchsorted(shared[k], np.array(mine) - 1e-12)
        assert np.all(np.diff(idx) >= 0), f"q edits of client {k} out of order"


# --- many clients ------------------------------------------------------------------------------
CLIENTS_SECONDS = float(os.environ.get("ROLLOBS_CLIENTS_SECONDS", "60"))
LIGHT_STEPS = (10, 20, 40, 80, 160)  # lightweight clients added on top of the browsers, 15 s each
BROWSERS = int(os.environ.get("ROLLOBS_BROWSERS", "10"))


def _browser_cpu(root_pid: int) -> tuple[float, float]:
    """CPU seconds of the Chromium processes below ``root_pid`` and of playwright's
    driver (node)."""
    chrome = driver = 0.0
    for pid in descendants(root_pid):
        try:
            comm = Path(f"/proc/{pid}/comm").read_text().strip()
        except OSError:
            continue
        if "chrom" in comm or "headless" in comm:
            chrome += proc_cpu(pid)
        elif comm == "node":
            driver += proc_cpu(pid)
    return chrome, driver


@pytest.mark.slow
@pytest.mark.browser
def test_ten_browsers_and_lightweight_clients_hold_real_time():
    """`rollobs serve` (default settings) with ten Chromium contexts of one browser for
    60 s (ROLLOBS_CLIENTS_SECONDS): simulated time keeps up with the wall clock (at most
    0.5 s behind after 60 s). Then lightweight websocket clients are added in steps
    (LIGHT_STEPS) until the simulation falls behind; the figures are printed (-s):
    real-time factor, server CPU, the browsers' CPU, the test process's CPU.

    The server runs in a session of its own, as when a user starts it from a terminal
    and opens the pages in a browser started elsewhere. ROLLOBS_SERVER_SESSION=shared
    starts it in the test's session instead, beside the browsers: Linux then shares
    the CPU among all their threads, and ten pages' software WebGL starve the run
    (docs/reliability.md has both figures)."""
    pytest.importorskip("playwright.sync_api")
    from playwright.sync_api import sync_playwright

    if chromium.unavailable():
        pytest.skip(chromium.unavailable())
    s = Served(own_session=os.environ.get("ROLLOBS_SERVER_SESSION", "own") != "shared")
    me = os.getpid()
    light: list[WireClient] = []
    rows = []

    def measure(seconds: float, wait) -> dict:
        t0, w0 = shown_t(w, su), time.perf_counter()
        c_srv, (c_chr, c_drv), c_me = proc_cpu(s.proc.pid), _browser_cpu(me), time.process_time()
        wait(seconds)
        t1, w1 = shown_t(w, su), time.perf_counter()
        chr1, drv1 = _browser_cpu(me)
        dw = w1 - w0
        return dict(
            wall=dw,
            sim=t1 - t0,
            rtf=(t1 - t0) / dw,
            lag=dw - (t1 - t0),
            server=(proc_cpu(s.proc.pid) - c_srv) / dw,
            chrome=(chr1 - c_chr) / dw,
            driver=(drv1 - c_drv) / dw,
            tests=(time.process_time() - c_me) / dw,
            load=os.getloadavg()[0],
        )

    try:
        with sync_playwright() as pw:
            b = chromium.launch(pw)
            try:
                ctxs = [b.new_context(viewport={"width": 1500, "height": 950}) for _ in range(BROWSERS)]
                pages = [c.new_page() for c in ctxs]
                for p in pages:  # one after the other: ten at once on two cores take minutes
                    p.goto(s.url)
                    p.get_by_text("Run control").first.wait_for(timeout=180_000)
                    p.locator(".uplot canvas").first.wait_for(timeout=180_000)
                with WireClient(s.url) as w:
                    su = status_uuid(w)
                    pages[0].wait_for_timeout(3000)  # past the connects
                    a = measure(CLIENTS_SECONDS, lambda sec: pages[0].wait_for_timeout(sec * 1000))
                    rows.append((f"{BROWSERS} browsers", a))
                    for n in LIGHT_STEPS:
                        while len(light) < n:
                            light.append(WireClient(s.url, decode=False).start())
                        pages[0].wait_for_timeout(2000)
                        r = measure(15.0, lambda sec: pages[0].wait_for_timeout(sec * 1000))
                        received = sum(c.bytes for c in light) / 1e6
                        rows.append((f"{BROWSERS} browsers + {n} light", dict(r, light_mb=received)))
                        if r["rtf"] < 0.98 or s.proc.poll() is not None:
                            break
                    for c in light:
                        c.close()
                    alive = [p.evaluate("1 + 1") == 2 for p in pages]
                for c in ctxs:
                    c.close()
            finally:
                b.close()
        rc, out, err, took = s.interrupt(signal.SIGINT)
    finally:
        for c in light:
            c.close()
        s.kill()
    print()
    for name, r in rows:
        print(
            f"clients: {name}: {r['sim']:.2f} s simulated in {r['wall']:.2f} s ({r['rtf']:.3f}× real time, "
            f"{r['lag']:+.2f} s behind); CPU per wall second: server {r['server']:.2f}, Chromium {r['chrome']:.2f}, "
            f"playwright driver {r['driver']:.2f}, test process {r['tests']:.2f}; load average {r['load']:.1f}"
        )
    assert all(alive)
    assert rc == 0 and "Traceback" not in err, err
    assert rows[0][1]["lag"] <= 0.5, rows[0]  # ten browsers: real time held
