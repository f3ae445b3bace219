"""What a browser can send, over the websocket directly (not through the widgets), and
what the server exposes (issue 6, "From the browser" and "Security").

A ``WireClient`` (rollobs_app.bench_load) speaks viser's protocol as the page's
worker does, so these tests send what no widget would: values outside a slider's
range, NaN, inf, wrong types, names of server paths for the scenario dropdown,
properties that would rewire a control, uploads over the limit or lying about their
size. One test sends the same bytes from a real Chromium page."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import msgspec.msgpack
import numpy as np
import pytest
from helpers import wait_for as wait_until

from rollobs_app import scenario as sc
from rollobs_app.bench import browser as chromium
from rollobs_app.bench.browser import free_port
from rollobs_app.bench.load import CAMERA, WireClient, viser_protocol
from rollobs_app.dashboard import app as app_module
from rollobs_app.dashboard.app import Dashboard
from rollobs_app.dashboard.guard import uuid_of

ROOT = Path(__file__).resolve().parent.parent
GOLDEN = ROOT / "tests" / "data" / "golden_1s.rrd"
MB = 2**20


@pytest.fixture
def dash(tmp_path):
    d = Dashboard("paper_mu_split", port=free_port(), record_dir=tmp_path / "rec", max_upload=1 * MB).start()
    yield d
    d.stop()


@pytest.fixture
def wire(dash):
    with WireClient(dash.url) as c:
        assert c.wait(lambda: dash.server.get_clients() and dash.frames >= 1, timeout=60.0)  # controls synced once
        yield c


def theta1_now(dash) -> float:
    return dash.live.latest.scenario.friction.theta_1[-1][1]


BAD = [float("nan"), float("inf"), -float("inf"), "2.0", "abc", [1.0, 2.0], {"v": 1}, None, True]


@pytest.mark.integration
def test_slider_values_outside_their_range_are_clamped(dash, wire):
    """θ1 ∈ [0.1, 4], log₁₀ q ∈ [0, 4], speed ∈ [0.05, 100]×, window ∈ [2, 60] s: a
    value past either end reaches the simulation as that end, never as sent."""
    u = uuid_of(dash.theta[0])
    wire.update(u, value=1e9)
    assert wait_until(lambda: theta1_now(dash) == 4.0)
    wire.update(u, value=-5)  # an int, below the range
    assert wait_until(lambda: theta1_now(dash) == 0.1)
    wire.update(uuid_of(dash.q.handle), value=99.0)  # log₁₀ q = 99 would be q = 1e99
    assert wait_until(lambda: dash.live.latest.scenario.observer.q == pytest.approx(1e4))
    wire.update(uuid_of(dash.speed.handle), value=1e6)
    assert wait_until(lambda: dash.live.latest.speed == pytest.approx(100.0))
    wire.update(uuid_of(dash.window), value=-1e300)
    assert wait_until(lambda: dash.live.latest.window_seconds == 2.0)
    assert dash.guard.clamped == 5 and dash.guard.refused == 0
    assert dash.theta[0].value == 0.1 and dash.theta[0].min == 0.1 and dash.theta[0].max == 4.0


@pytest.mark.integration
def test_nan_inf_and_wrong_types_are_refused(dash, wire):
    """Not a finite real number (or, for a dropdown, not one of its options; for a
    checkbox, not a bool): dropped before viser stores it; the run is untouched."""
    wire.update(uuid_of(dash.theta[0]), value=2.5)
    assert wait_until(lambda: theta1_now(dash) == 2.5)
    before = dash.live.latest.scenario
    targets = [
        dash.theta[0],
        dash.q.handle,
        dash.noise1,
        dash.steer_amp,
        dash.record_cb,
        dash.scheme,
        dash.segments,
        dash.run_buttons,
        dash.reset_btn,
        dash.upload,
    ]
    sent = 0
    for h in targets:
        for v in BAD:
            if v is True and h in (dash.record_cb, dash.reset_btn):
                continue  # a valid value for these two
            wire.update(uuid_of(h), value=v)
            sent += 1
    wire.update(uuid_of(dash.theta[0]), value=3.0)  # a good value after them all is applied
    assert wait_until(lambda: theta1_now(dash) == 3.0)
    assert dash.guard.refused == sent == 88 and dash.guard.clamped == 0
    assert dash.live.latest.recording is None and dash.live.latest.t > 0.1  # no toggle, no reset
    after = dash.live.latest.scenario
    assert after.observer == before.observer and after.sensors == before.sensors
    assert after.steering == before.steering and after.numerics == before.numerics
    snap = dash.live.latest
    assert snap.status == "running" and np.all(np.isfinite(snap.row[snap.known]))
    assert dash.theta[0].value == 3.0 and dash.scheme.value == "characteristics"


@pytest.mark.integration
def test_typed_gains_take_only_short_text_and_numbers_in_range(dash, wire, monkeypatch):
    """A gain's text box takes strings of at most 100 characters (the guard); a string
    that is no number in the slider's range changes nothing (the page is told so); a
    good one applies."""
    from rollobs_app.dashboard.app import LogSlider

    monkeypatch.setattr(LogSlider, "TYPED_SETTLE", 0.05)  # the typing pause, shortened: each text is final
    before = dash.live.latest.scenario.observer
    box = uuid_of(dash.gamma.box)
    for v in (5.0, None, [1], "9" * 101):
        wire.update(box, value=v)
    assert wait_until(lambda: dash.guard.refused == 4)
    for text in ("nan", "1e99", "-5", "abc", "0"):
        wire.update(box, value=text)
        said = f"{text!r} is not a number"
        assert wire.wait(
            lambda said=said: any(t == "Not applied" and said in b for t, b in wire.notifications), timeout=60.0
        ), wire.notifications
    assert dash.live.latest.scenario.observer == before
    wire.update(box, value=" 2.5e3 ")
    assert wait_until(lambda: dash.live.latest.scenario.observer.Gamma == (2500.0, 2500.0))
    assert dash.gamma.handle.label == "Γ = 2.5e3"


@pytest.mark.integration
def test_messages_cannot_rewire_a_control(dash, wire):
    """viser setattr's any key it is sent: ``update_cb`` would unhook the server's
    callbacks, ``removed`` would kill the control. Only ``value`` passes."""
    u = uuid_of(dash.theta[0])
    for updates in (
        {"update_cb": []},
        {"removed": True},
        {"props": {}},
        {"value": 1.5, "sync_cb": None},
        {"min": -100.0},
        {},
        {"value": 1.5, "label": "pwned"},
    ):
        wire.send({"type": "GuiUpdateMessage", "uuid": u, "updates": updates})
    wire.send({"type": "GuiUpdateMessage", "uuid": "no-such-control", "updates": {"value": 1.0}})
    wire.send({"type": "GuiUpdateMessage", "uuid": ["not", "a", "string"], "updates": {"value": 1.0}})
    wire.update(u, value=1.7)
    assert wait_until(lambda: theta1_now(dash) == 1.7)  # still hooked up
    assert dash.guard.refused == 9
    impl = dash.theta[0]._impl  # viser's own state of the control: what a message could have rewired
    assert len(impl.update_cb) == 1 and not impl.removed and impl.sync_cb is not None
    assert dash.theta[0].min == 0.1 and dash.theta[0].label.startswith("θ1")
    assert dash.live.latest.scenario.friction.theta_1[-1][1] != 1.5


@pytest.mark.integration
def test_scenario_dropdown_takes_only_bundled_names(dash, wire, tmp_path, monkeypatch):
    """Server paths, traversal, a valid TOML elsewhere on disk: refused before any file
    is opened; a bundled name loads."""
    opened = []
    real_load = app_module.load
    monkeypatch.setattr(app_module, "load", lambda p: (opened.append(str(p)), real_load(p))[1])
    outside = tmp_path / "evil.toml"
    outside.write_text((ROOT / "scenarios" / "paper_mu_split.toml").read_text())
    u = uuid_of(dash.scenario_dd)
    for name in (
        "../../etc/passwd",
        "/etc/passwd",
        str(outside),
        "../scenarios/paper_mu_split.toml",
        "paper_mu_split.toml",
        "no_excitation\x00",
        "",
    ):
        wire.update(u, value=name)
    assert wait_until(lambda: dash.guard.refused == 7)
    assert opened == []
    assert dash.scenario_dd.value == "paper_mu_split" and dash.live.latest.scenario_name == "paper_mu_split"
    wire.update(u, value="no_excitation")
    assert wait_until(lambda: dash.live.latest.scenario_name == "no_excitation")
    assert opened == [str(sc.bundled()["no_excitation"])]


@pytest.mark.integration
def test_uploads_over_the_limit_are_refused(dash, wire):
    """1 MB limit: a file announced over it is dropped at the start; one that announces
    100 bytes and sends 3 MB is dropped as soon as its parts pass the limit (nothing
    past it is buffered); neither reaches the reader."""
    states = dash.server.gui._current_file_upload_states
    u = uuid_of(dash.upload)
    wire.upload(u, "big.rrd", b"\x00" * (2 * MB))
    assert wire.wait(lambda: any("big.rrd" in body for _, body in wire.notifications), timeout=60.0)
    tid = wire.upload(u, "liar.rrd", b"\x00" * (3 * MB), declared_size=100, part_size=256 * 1024)
    assert wire.wait(lambda: dash.guard.uploads_cut == 1, timeout=60.0)
    assert wait_until(lambda: not states)  # viser's own record of the upload, dropped
    assert tid not in states
    assert dash.playback is None and dash.upload.value.content == b""  # never delivered
    assert wire.wait(
        lambda: any("liar.rrd" in body and "limit" in body for _, body in wire.notifications), timeout=60.0
    )  # the notice comes after the cut: waited for, not assumed


@pytest.mark.integration
def test_upload_is_read_in_a_temp_dir_and_cleaned_up(dash, wire, tmp_path):
    """A real recording named like a server path opens for playback; neither it nor a
    junk file leaves anything behind, and nothing is written where the name points."""
    u = uuid_of(dash.upload)
    tmp = dash.tmp_dir
    target = tmp_path / "escaped.rrd"
    wire.upload(u, "junk.rrd", b"\x00garbage" * 100)
    assert wire.wait(lambda: any(b.startswith("junk.rrd: ") for _, b in wire.notifications), timeout=60.0)
    assert not any(str(tmp) in b for _, b in wire.notifications)  # no server path shown
    wire.upload(u, str(Path("..") / ".." / target), GOLDEN.read_bytes())
    assert wait_until(lambda: dash.playback is not None, timeout=60.0)
    assert not target.exists()
    assert [p.name for p in tmp.iterdir() if p.name.startswith("upload-")] == []
    assert dash.live.latest.status == "running"


@pytest.mark.integration
def test_a_recording_cut_short_plays_as_far_as_it_goes_with_a_warning(dash, wire):
    data = GOLDEN.read_bytes()
    wire.upload(uuid_of(dash.upload), "cut.rrd", data[: int(0.6 * len(data))])
    assert wait_until(lambda: dash.playback is not None, timeout=60.0)
    assert wire.wait(
        lambda: any(
            t == "Recording cut short" and b.startswith("cut.rrd: recording cut short") for t, b in wire.notifications
        ),
        timeout=60.0,
    )
    assert dash.playback.t1 < 1.0
    assert wire.wait(lambda: "⚠ recording cut short" in (wire.content(uuid_of(dash.pb_md)) or ""), timeout=60.0)


def _listening(port: int) -> set[str]:
    """Local addresses (hex, as /proc/net/tcp writes them) listening on ``port``."""
    out = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        if not os.path.exists(table):
            continue
        for line in Path(table).read_text().splitlines()[1:]:
            f = line.split()
            addr, p = f[1].rsplit(":", 1)
            if int(p, 16) == port and f[3] == "0A":  # LISTEN
                out.add(addr)
    return out


def _serve(*args: str) -> tuple[subprocess.Popen, int]:
    port = free_port()
    proc = subprocess.Popen(
        [sys.executable, "-m", "rollobs_app", "serve", "--port", str(port), "--paused", *args],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    for line in proc.stdout:  # up and serving once it prints its URL
        if line.startswith("rollobs dashboard: http"):
            break
    return proc, port


@pytest.mark.integration
def test_binds_loopback_by_default_and_warns_for_other_hosts():
    """`rollobs serve` listens on 127.0.0.1 only; `--host 0.0.0.0` is a classroom (pages
    are viewers, the presenter's URL carries a token: docs/classroom.md); with
    `--viewers-can-control` it says that anyone on the network can drive the simulation,
    and without it that anyone can watch."""
    assert Dashboard.__init__.__kwdefaults__["host"] == "127.0.0.1"
    results = []
    for extra in ((), ("--host", "0.0.0.0"), ("--host", "0.0.0.0", "--viewers-can-control")):
        proc, port = _serve(*extra)
        try:
            addrs = _listening(port)
            said = proc.stdout.readline() if extra == ("--host", "0.0.0.0") else ""  # its next line
        finally:
            proc.send_signal(signal.SIGTERM)
            out, err = proc.communicate(timeout=30)
        results.append((addrs, said + out, err, proc.returncode))
    (lo, out_lo, err_lo, rc_lo), (room, out_room, err_room, rc_room), (lab, _, err_lab, rc_lab) = results
    assert lo == {"0100007F"}, lo  # 127.0.0.1
    assert "warning" not in err_lo and "classroom" not in out_lo and rc_lo == 0
    assert room == lab == {"00000000"}, (room, lab)  # 0.0.0.0
    assert "warning: serving on 0.0.0.0: anyone who can reach this address can watch the run" in err_room
    assert "can control" not in err_room and "rollobs classroom: pages opened at" in out_room and rc_room == 0
    assert "/?token=" in out_room and "0.0.0.0" not in out_room  # the machine's address, which a browser can open
    assert "warning: serving on 0.0.0.0: anyone" in err_lab and rc_lab == 0
    assert "Traceback" not in err_lo + err_room + err_lab


@pytest.mark.browser
def test_a_page_cannot_push_bad_values_over_its_websocket(dash, tmp_path):
    """The same bytes from a real Chromium page: a socket the page opens itself sends
    θ1 = 1e9, NaN, and a path for the scenario dropdown."""
    pytest.importorskip("playwright.sync_api")
    from playwright.sync_api import sync_playwright

    if chromium.unavailable():
        pytest.skip(chromium.unavailable())
    u = uuid_of(dash.theta[0])
    msgs = [
        CAMERA,
        {"type": "GuiUpdateMessage", "uuid": u, "updates": {"value": 1e9}},
        {"type": "GuiUpdateMessage", "uuid": u, "updates": {"value": float("nan")}},
        {"type": "GuiUpdateMessage", "uuid": uuid_of(dash.scenario_dd), "updates": {"value": "/etc/passwd"}},
    ]
    frames = [list(msgspec.msgpack.encode(m)) for m in msgs]
    with sync_playwright() as p:
        b = chromium.launch(p)
        try:
            ctx = b.new_context()
            page = ctx.new_page()
            page.goto(dash.url)
            page.get_by_text("Run control").first.wait_for(timeout=30_000)
            sent = page.evaluate(
                """async ([url, proto, frames]) => {
                     const ws = new WebSocket(url, [proto]);
                     ws.binaryType = "arraybuffer";
                     await new Promise((ok, bad) => { ws.onopen = ok; ws.onerror = bad; });
                     for (const f of frames) { ws.send(new Uint8Array(f)); await new Promise(r => setTimeout(r, 100)); }
                     await new Promise(r => setTimeout(r, 300));
                     ws.close();
                     return frames.length; }""",
                [dash.url.replace("http", "ws"), viser_protocol(), frames],
            )
            assert sent == 4
            assert wait_until(lambda: theta1_now(dash) == 4.0)
            assert wait_until(lambda: dash.guard.clamped == 1 and dash.guard.refused == 2)  # all four arrived
            assert theta1_now(dash) == 4.0 and dash.live.latest.scenario_name == "paper_mu_split"
            assert dash.guard.clamped == 1 and dash.guard.refused == 2
            ctx.close()
        finally:
            b.close()
