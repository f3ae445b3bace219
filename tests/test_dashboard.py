"""The dashboard in real headless Chromium (playwright, STACK.md): one browser per
module, a fresh context per test, one server per test whose port is free after stop."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("playwright.sync_api")
pytestmark = pytest.mark.browser

from helpers import wait_for  # noqa: E402
from playwright.sync_api import sync_playwright  # noqa: E402

from rollobs_app import scenario as sc  # noqa: E402
from rollobs_app.bench import browser as chromium  # noqa: E402
from rollobs_app.bench.browser import free_port, port_is_free  # noqa: E402
from rollobs_app.dashboard import plots, readouts  # noqa: E402
from rollobs_app.dashboard.app import Dashboard  # noqa: E402
from rollobs_app.dashboard.guard import uuid_of  # noqa: E402
from rollobs_app.dashboard.readouts import fmt  # noqa: E402
from rollobs_app.io.logs import read_log  # noqa: E402

# [s] the most a wait here takes: a machine that other work shares (CI) can be slow; each
# wait returns as soon as its condition holds
DEADLINE = 60.0

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def browser():
    reason = chromium.unavailable()
    if reason:
        pytest.skip(reason)
    with sync_playwright() as p:
        b = chromium.launch(p)
        yield b
        b.close()


@pytest.fixture
def serve(tmp_path):
    """serve(scenario=..., **kw) → a started Dashboard, stopped (port freed) after the test."""
    made = []

    def make(scenario="paper_mu_split", **kw):
        d = Dashboard(scenario, port=free_port(), record_dir=tmp_path / "rec", **kw).start()
        made.append(d)
        return d

    yield make
    for d in made:
        port = d.port
        d.stop()
        assert port_is_free(port), "the server's port must be free after stop"


class Page:
    """A fresh browser context on the dashboard, with helpers that drive viser's DOM."""

    def __init__(self, browser, dash: Dashboard) -> None:
        self.dash = dash
        self.ctx, self.page = chromium.open_page(browser, dash)

    def close(self) -> None:
        self.ctx.close()

    def el(self, handle):
        return self.page.locator(f'[id="{uuid_of(handle)}"]')

    def text_box(self, handle):
        """A text input (viser gives its uuid to the label's ``for``, not to the input)."""
        return (
            self.page.locator(f'label[for="{uuid_of(handle)}"]')
            .locator("xpath=ancestor::div[.//input][1]")
            .locator("input")
            .first
        )

    def fill_slider(self, handle, value: float) -> None:
        box = self.el(handle).locator("xpath=..").locator("input.mantine-NumberInput-input")
        box.fill(str(value))
        box.press("Enter")

    def press_slider(self, handle, target: float) -> float:
        """Move a slider with the keyboard to about ``target`` (the log sliders have no
        number box); the value the browser's slider then holds."""
        thumb = self.el(handle).locator('[role="slider"]')
        thumb.focus()
        if target >= handle.max or target <= handle.min:
            thumb.press("End" if target >= handle.max else "Home")
        else:
            n = round((target - float(thumb.get_attribute("aria-valuenow"))) / handle.step)
            for _ in range(abs(n)):
                thumb.press("ArrowRight" if n > 0 else "ArrowLeft")
        return float(thumb.get_attribute("aria-valuenow"))

    def click(self, name: str) -> None:
        self.page.get_by_role("button", name=name).first.click()

    def tab(self, name: str) -> None:
        self.page.get_by_role("tab", name=name).first.click()

    def plot(self, handle) -> list[list[float]]:
        """The data arrays the browser's uPlot chart currently holds."""
        return self.page.evaluate(
            "(id) => { const u = window.__viserTestpoints.uplots[id].chart; return u.data.map(a => Array.from(a)); }",
            uuid_of(handle),
        )

    def status(self) -> str:
        """The status line at the top of the control panel (markdown has no DOM id)."""
        return self.page.locator("h3", has_text="t = ").first.locator("xpath=..").inner_text(timeout=60_000)

    def wait(self, pred, timeout: float = DEADLINE, step: int = 50) -> bool:
        """``pred`` holds within ``timeout`` s (the page's own wait between polls)."""
        return wait_for(pred, max(timeout, DEADLINE), step / 1000, sleep=lambda s: self.page.wait_for_timeout(s * 1000))


@pytest.fixture
def page(browser):
    opened = []

    def make(dash):
        p = Page(browser, dash)
        opened.append(p)
        return p

    yield make
    for p in opened:
        p.close()


def test_live_view_streams_and_reacts_to_the_controls(serve, page):
    """Loads; plots get new data every frame; the θ1 slider changes the plant and θ̂1
    follows within 5 % in 5 s of simulated time; pause stops time; reset returns to 0."""
    d = serve(speed=4.0)  # as fast as the machine allows, up to 4×; the checks count simulated time
    p = page(d)
    p.page.wait_for_selector(".uplot canvas")
    assert p.page.locator(".uplot").count() == 6
    ends = []
    for _ in range(10):  # after each frame the server pushes (fewer a second while the run lags 4×)
        f = d.frames
        assert p.wait(lambda f=f: d.frames > f, timeout=3.0, step=5)
        p.page.wait_for_timeout(30)
        ends.append(p.plot(d.p_theta)[0][-1])
    assert len(set(ends)) >= 8 and ends == sorted(ends), ends  # new data in (nearly) every frame
    x, *profiles = p.plot(d.p_prof)
    assert len(x) == 51 and x[0] == 0.0 and x[-1] == 1.0 and len(profiles) == 4
    assert all(len(a) <= 1001 for a in p.plot(d.p_err))
    assert "real time" in p.status()

    # after the scenario's own jump at t = 5 s: it moves θ2 too, and θ̂1 would be
    # disturbed by it within the 5 s checked below (up to 5.5 s to settle, offline)
    assert p.wait(lambda: d.live.latest.t > 5.5)
    p.tab("Tune")
    p.fill_slider(d.theta[0], 2.0)
    assert p.wait(lambda: d.live.latest.value("theta_1") == 2.0)
    steps = d.live.latest.scenario.friction.theta_1
    t_change = steps[-1][0]
    assert steps[-1][1] == 2.0

    def in_browser():
        t, th1, thh1 = (np.array(a) for a in p.plot(d.p_theta)[:3])
        ok = (t >= t_change) & (th1 == 2.0) & (np.abs(thh1 - 2.0) <= 0.05 * 2.0)
        return t, ok

    # one read of the plot once it covers 6 s after the change: θ̂1 crosses the 5 % band
    # several times on the way, so an instant in the band proves nothing
    assert p.wait(lambda: in_browser()[0][-1] > t_change + 6.0, timeout=60.0, step=250)
    t, ok = in_browser()
    assert ok[-1], "θ̂1 is not within 5 % of the new θ1 = 2"
    bad = np.flatnonzero(~ok & (t >= t_change))
    t_conv = t[bad[-1] + 1] if len(bad) else t_change
    assert t_conv - t_change <= 5.0

    p.tab("Run")
    p.click("Pause")
    assert p.wait(lambda: "paused" in p.status())
    t = d.live.snapshot().t
    shown = p.status()
    assert [d.live.snapshot().t for _ in range(3)] == [t, t, t] and p.status() == shown
    p.click("Reset")
    assert p.wait(lambda: "t = 0.00 s" in p.status())
    assert d.live.latest.t == 0.0


def test_save_settings_and_switch_scenario(serve, page, tmp_path):
    """ "Save settings" gives a TOML that `rollobs run` accepts; the dropdown switches the run.
    (Paused: edits, downloads and switches do not need time to run, and a page that
    is not streaming answers faster on a busy machine.)"""
    short = sc.load(sc.resolve("paper_mu_split")).edit("run.duration", 0.5)
    d = serve(short, name="paper_mu_split", running=False)
    p = page(d)
    p.tab("Tune")
    shown = p.press_slider(d.q.handle, 2.0)  # log₁₀ q ≈ 2 (arrow steps of 0.02 from log₁₀ 50)
    assert abs(shown - 2.0) <= 0.02
    q = 10.0**shown
    assert p.wait(lambda: d.live.latest.scenario.observer.q == pytest.approx(q))
    assert p.wait(lambda: p.page.get_by_text(d.q.label(q), exact=True).is_visible())  # q, not log₁₀ q
    assert p.el(d.q.handle).locator("xpath=..").locator("input.mantine-NumberInput-input").is_hidden()
    p.text_box(d.gamma.box).fill("5e4")  # a typed gain is held exactly, and moves the slider
    assert p.wait(lambda: d.live.latest.scenario.observer.Gamma == (50000.0, 50000.0))
    assert p.wait(lambda: p.page.get_by_text("Γ = 5e4", exact=True).is_visible())
    thumb = p.el(d.gamma.handle).locator('[role="slider"]')
    assert p.wait(lambda: abs(float(thumb.get_attribute("aria-valuenow")) - math.log10(5e4)) < 0.02)
    p.text_box(d.psi.box).fill("fifty")  # not a number: said, and not applied
    p.page.locator(".mantine-Notification-root").filter(has_text="'fifty' is not a number").first.wait_for(
        timeout=60_000
    )
    assert d.live.latest.scenario.observer.psi == short.observer.psi
    p.page.get_by_text("ψ ×/÷", exact=True).locator("xpath=ancestor::div[.//button][1]").get_by_role(
        "button", name="×10"
    ).click()  # exactly ten times
    assert p.wait(lambda: d.live.latest.scenario.observer.psi == 10 * short.observer.psi)
    assert p.wait(lambda: p.text_box(d.psi.box).input_value() == readouts.exact(10 * short.observer.psi))
    p.tab("Run")
    with p.page.expect_download() as dl:
        p.click("Save settings (.toml)")
    path = tmp_path / "saved.toml"
    dl.value.save_as(path)
    r = subprocess.Popen(
        [sys.executable, "-m", "rollobs_app", "run", str(path), "--quiet"],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert sc.load(path).observer.q == pytest.approx(q)
    assert sc.load(path).observer.Gamma == (50000.0, 50000.0) and "50000.0" in path.read_text()
    assert sc.load(path).observer.psi == 10 * short.observer.psi

    p.el(d.scenario_dd).click()
    p.page.get_by_role("option", name="no_excitation").click()
    assert p.wait(lambda: d.live.latest.scenario_name == "no_excitation")
    assert d.live.latest.scenario.steering.front.amplitude == ()
    assert p.wait(lambda: "no_excitation" in p.status())
    own_text = sc.load(sc.resolve("no_excitation")).meta.description
    assert p.wait(lambda: p.page.get_by_text(own_text, exact=True).is_visible())  # its description
    own = sc.load(sc.resolve("no_excitation"))
    assert d.live.latest.t == 0.0 and d.live.latest.scenario == own  # a new run with its own settings (q too)

    out, err = r.communicate(timeout=120)
    assert r.returncode == 0, err
    assert "final θ̂" in out


def test_bad_uploads_are_refused_in_one_line_and_the_server_lives_on(serve, page):
    """A text file, garbage and a file over the limit: each is refused with a notice that
    names it, and the run goes on. Another page with the upload button on screen sees no
    upload progress of its own (viser 1.1 sent it every page: "Uploading undefined")."""
    d = serve(running=False, max_upload=3 * 2**20)
    p, other = page(d), page(d)
    other.tab("Record")
    p.tab("Record")
    sel = f'[id="file_upload_{uuid_of(d.upload)}"]'
    cases = [
        ("notes.txt", b"hello", "Cannot open this file"),
        ("junk.rrd", b"\x00garbage" * 50, "Cannot open this file"),
        ("big.rrd", b"\x00" * (3 * 2**20 + 1), "Upload refused"),
    ]
    notices = p.page.locator(".mantine-Notification-root")
    for name, content, title in cases:
        p.page.set_input_files(sel, files=[{"name": name, "mimeType": "application/octet-stream", "buffer": content}])
        # its own progress (closed a few seconds after the upload ends: looked for at once)
        notices.filter(has_text=f"Uploading {name}").first.wait_for(timeout=60_000)
        notices.filter(has_text=title).filter(has_text=name).first.wait_for(timeout=60_000)
    other.page.wait_for_timeout(300)
    assert other.page.locator(".mantine-Notification-root").filter(has_text="Uploading").count() == 0
    assert d.playback is None
    p.tab("Run")
    p.click("Run")
    assert p.wait(lambda: d.live.latest.t > 0.2)  # the server lives on
    assert p.wait(lambda: "real time" in p.status())


def test_record_download_and_replay(serve, page, tmp_path):
    """A recording downloads, replays after upload (scrubber, pause) and the way back to
    live works. (Paused while the page uploads and downloads: a page that is not
    streaming answers faster.)"""
    d = serve(speed=2.0)
    p = page(d)
    sel = f'[id="file_upload_{uuid_of(d.upload)}"]'
    assert p.wait(lambda: "real time" in p.status())
    p.tab("Record")
    p.el(d.record_cb).check()
    assert p.wait(lambda: d.live.latest.recording is not None)
    t_on = d.live.latest.t
    p.tab("Tune")
    p.fill_slider(d.theta[1], 1.5)
    assert p.wait(lambda: d.live.latest.value("theta_2") == 1.5)
    assert p.wait(lambda: d.live.latest.t > t_on + 1.0)
    p.tab("Run")
    p.click("Pause")
    p.tab("Record")
    with p.page.expect_download() as dl:
        p.click("Download .rrd")
    rrd = tmp_path / "run.rrd"
    dl.value.save_as(rrd)
    from rollobs_app.io import rrd as recording

    traj = recording.read(rrd)
    assert traj.t[-1] > t_on + 1.0 and [e.key for e in traj.events] == ["friction.theta_2"]
    p.page.set_input_files(
        sel, files=[{"name": "run.rrd", "mimeType": "application/octet-stream", "buffer": rrd.read_bytes()}]
    )
    assert p.wait(lambda: "Playback" in p.status()), p.page.locator(".mantine-Notification-root").all_inner_texts()
    assert p.page.get_by_role("button", name="Back to live mode").is_visible()
    p.click("Pause")
    assert p.wait(lambda: not d.playback.playing)
    target = round(float(traj.t[0]) + 0.5, 2)  # the recording starts where the toggle was set
    p.fill_slider(d.pb_time, target)
    assert p.wait(lambda: abs(p.plot(d.p_theta)[0][-1] - target) < 0.02), (
        target,
        p.plot(d.p_theta)[0][-1],
        d.playback.snapshot().t,
        d.pb_time.value,
        d.playback.playing,
    )
    assert p.plot(d.p_theta)[0][0] >= traj.t[0] - 1e-9
    p.click("Back to live mode")
    assert p.wait(lambda: "Playback" not in p.status())


def test_restart_and_compare_lines_a_pin_from_t_over_100_up_with_the_new_run(serve, page, tmp_path):
    """Pinned at t > 100, then restarted with Γ ×10: the faint traces show the pinned run
    at the same time since start (not at t > 100), under the new run, whose θ̂ differs;
    aligned on the friction change, they move to the friction change."""
    d = serve(running=False)
    p = page(d)
    assert p.wait(lambda: d.live.latest.engine == "numba", timeout=120.0)  # 100 s of run, quickly
    d.live.step_once(round(101.0 / d.live.sim.h))
    assert p.wait(lambda: d.live.latest.t > 100.0, timeout=60.0)
    p.tab("Tune")
    p.text_box(d.gamma.box).fill("5e4")
    assert p.wait(lambda: d.live.latest.scenario.observer.Gamma == (5e4, 5e4))
    p.tab("Run")
    p.click("Restart and compare")
    assert p.wait(lambda: d.live.latest.t == 0.0)
    d.live.step_once(round(6.0 / d.live.sim.h))  # past the paper's jump at t = 5
    assert p.wait(lambda: d.live.latest.t >= 6.0 - 1e-9, timeout=60.0)
    pin = d.pin
    assert pin.t[0] == 0.0 and pin.t[-1] > 100.0 and pin.t_change == pytest.approx(5.0)
    assert "started with q = 50, ψ = 50, Γ = 5e3, 5e3 (1 change since)" in pin.label
    assert p.wait(
        lambda: "Aligned on the run start" in p.page.get_by_text("Pinned (faint traces)").inner_text(), timeout=5.0
    )
    assert p.wait(lambda: p.plot(d.p_theta)[0][-1] == pytest.approx(6.0))  # the page has the frame
    t, _, live1, _, _, pin1, _ = p.plot(d.p_theta)
    t, live1, pin1 = map(np.array, (t, live1, pin1))
    assert t[0] < 1.0 and t[-1] == pytest.approx(6.0)
    np.testing.assert_allclose(pin1, np.interp(t, pin.t, pin.traces["theta_hat_1"]), rtol=1e-6, atol=1e-9)
    assert np.max(np.abs(pin1 - live1)) > 0.05  # Γ ×10 converges differently: the two traces part
    p.page.get_by_label("Align pin on").click()
    p.page.get_by_role("option", name="friction change").click()
    assert p.wait(
        lambda: "drawn at this run's, t = 5.00 s" in p.page.get_by_text("Pinned (faint traces)").inner_text(),
        timeout=5.0,
    )
    p.page.screenshot(path=str(tmp_path / "pin.png"))
    p.click("Clear pin")
    assert p.wait(lambda: not p.page.get_by_text("Pinned (faint traces)").is_visible())


def test_a_small_tuning_map_computes_and_a_cell_goes_to_the_live_run(serve, page, tmp_path):
    """A 4 × 4 map of Γ × ψ over 2 s computes in the background (the page stays live),
    shows 16 cells with the best one chosen and the live setting marked; another cell,
    applied, changes the run's gains and the Tune sliders; the export is the sweep's table."""
    d = serve(running=False)
    p = page(d)
    p.tab("Map")
    mt = d.map_tab
    for label, handle, value in (
        ("Horizontal: points", mt.axes["Horizontal"][4], 4),
        ("Vertical: points", mt.axes["Vertical"][4], 4),
        ("Horizon [s]", mt.horizon, 2),
    ):
        box = p.page.get_by_label(label)
        box.fill(str(value))
        box.press("Tab")
        assert p.wait(lambda handle=handle, value=value: handle.value == value), (label, handle.value)
    p.page.get_by_label("Figure of merit").click()
    p.page.get_by_role("option", name="final ‖θ̂ − θ‖ / ‖θ‖").click()
    assert p.wait(lambda: mt.metric_dd.value == "final ‖θ̂ − θ‖ / ‖θ‖")
    p.click("Compute map")
    assert p.wait(lambda: p.page.get_by_text("16 runs in").is_visible(), timeout=180.0), d.map_tab.status_md.content
    svg = p.page.locator('svg[aria-label="tuning map"]')
    # the status line and the map are two messages: the page may show the first before it draws the second
    assert p.wait(lambda: svg.locator("rect[data-cell]").count() == 16), svg.locator("rect[data-cell]").count()
    assert svg.locator("[data-mark]").count() == 1
    m = d.map_tab.map
    assert m.values.shape == (4, 4) and np.all(np.isfinite(m.values))
    assert svg.locator(f'[data-selected="{m.best()[0]},{m.best()[1]}"]').count() == 1
    assert "(the best cell)" in d.map_tab.cell_md.content
    p.page.screenshot(path=str(tmp_path / "map.png"), full_page=True)
    with p.page.expect_download() as dl:
        p.click("Export map (.csv)")
    exported = tmp_path / "map.csv"
    dl.value.save_as(exported)
    rows = exported.read_text().splitlines()
    assert rows[0].startswith("observer.psi,observer.Gamma,status,") and len(rows) == 17
    gx, gy = m.x.values[3], m.y.values[0]
    svg.locator('rect[data-cell="3,0"]').click()  # a click on a cell chooses it
    assert p.wait(lambda: d.map_tab.selected() == (3, 0))
    assert p.wait(lambda: svg.locator('[data-selected="3,0"]').count() == 1)
    best = m.best()
    assert svg.locator(f'[data-best="{best[0]},{best[1]}"]').count() == (best != (3, 0))  # still outlined
    assert not p.page.get_by_label("Map cell clicked").is_visible() and p.page.get_by_text("Compute map").is_visible()
    for label, value in (("Cell: horizontal", m.x.values[0]), ("Cell: vertical", gy)):  # the lists choose too
        p.page.get_by_label(label).click()
        p.page.get_by_role("option", name=fmt(value), exact=True).click()
    assert p.wait(lambda: d.map_tab.selected() == (0, 0))
    svg.locator('rect[data-cell="3,0"]').click()
    assert p.wait(lambda: d.map_tab.selected() == (3, 0))
    p.click("Apply this cell to the live run")
    assert p.wait(
        lambda: d.live.latest.scenario.observer.Gamma == (gx, gx) and d.live.latest.scenario.observer.psi == gy
    )
    p.tab("Tune")
    assert p.wait(lambda: d.gamma.value == pytest.approx(gx) and d.psi.value == pytest.approx(gy))
    assert p.page.get_by_text(f"Γ = {fmt(gx)}", exact=True).is_visible()


def test_flat_plots_keep_a_sensible_scale_and_legends_show_the_dash(serve, page):
    """A car at rest on a straight road: v_y, r and the PE level are exactly zero, and
    their axes show [-0.05, 0.05] and [0, 0.01], not uPlot's 0 to 100. The legends mark
    dashed series (θ, the estimates of v_y and r, ẑ) dashed and solid ones solid."""
    rest = sc.load(sc.resolve("paper_mu_split")).edits(
        {
            "initial.X": [0.0, 0.0],
            "initial.z": [0.0, 0.0],
            "steering.front.amplitude": [],
            "steering.front.omega": [],
            "steering.front.phase": [],
        }
    )
    d = serve(scenario=rest, running=False)
    p = page(d)
    d.live.step_once(400)
    assert p.wait(lambda: d.live.latest.t >= 0.2 - 1e-9)
    scale = "([id, key]) => { const s = window.__viserTestpoints.uplots[id].chart.scales[key]; return [s.min, s.max]; }"
    assert p.wait(lambda: max(abs(v) for v in p.plot(d.p_state)[1]) == 0.0 and len(p.plot(d.p_state)[0]) > 10)
    lo, hi = p.page.evaluate(scale, [uuid_of(d.p_state), "y"])
    assert lo == pytest.approx(-0.05) and hi == pytest.approx(0.05)
    lo, hi = p.page.evaluate(scale, [uuid_of(d.p_pe), "pe"])
    assert lo == pytest.approx(0.0, abs=1e-6) and hi == pytest.approx(0.01)
    legend = (
        "(id) => [...window.__viserTestpoints.uplots[id].chart.root.querySelectorAll('.u-series')].map(r => "
        "[r.querySelector('.u-label').textContent, getComputedStyle(r.querySelector('.u-marker')).borderTopStyle])"
    )
    theta, state, prof = (dict(p.page.evaluate(legend, uuid_of(h))) for h in (d.p_theta, d.p_state, d.p_prof))
    assert theta["θ1"] == theta["θ2"] == "dashed" and theta["θ̂1"] == theta["θ̂2"] == "solid", theta
    assert state["v̂_y"] == "dashed" and state["v_y"] == "solid", state
    assert prof["ẑ front"] == "dashed" and prof["z front"] == "solid", prof


def test_the_run_waits_for_the_first_browser(serve, page):
    d = serve(start_on_browser=True)
    s = d.live.snapshot()
    assert s.t == 0.0 and not s.running  # no page yet: nothing missed
    p = page(d)
    assert p.wait(lambda: d.live.latest.t > 0.2)


def test_two_tabs_share_the_run_help_speed_step_and_divergence(serve, page):
    """Two tabs see the same run (a step, a run or a pause in one shows in the other);
    the help panel loads from static/; the speed slider reaches 100×; an absurd Γ pauses
    with a visible message in both tabs and Reset recovers."""
    d = serve(running=False)
    a, b = page(d), page(d)
    assert len(d.server.get_clients()) == 2
    b.tab("Help")
    assert b.page.get_by_role("heading", name="What am I looking at?").is_visible()
    assert b.page.get_by_text("a larger θ is a more").first.is_visible()

    b.tab("Run")
    b.press_slider(d.speed.handle, d.speed.handle.max)  # its top, log₁₀ 100 (one key: End)
    assert a.wait(lambda: d.live.latest.speed == 100.0)
    assert a.wait(lambda: a.page.get_by_text("Speed = 100×", exact=True).is_visible())
    a.click("Step")  # one plot frame: 0.01 s
    assert b.wait(lambda: "t = 0.01 s" in b.status())
    assert a.wait(lambda: a.plot(d.p_theta)[0][-1] == b.plot(d.p_theta)[0][-1] == pytest.approx(0.01))
    b.click("Run")
    assert a.wait(lambda: "asked 100×" in a.status() and "real time" in a.status())
    a.click("Pause")
    assert b.wait(lambda: "paused" in b.status())
    t = d.live.latest.t
    assert t > 0.01 and not d.live.latest.running
    assert a.wait(lambda: f"t = {t:.2f} s" in a.status() and f"t = {t:.2f} s" in b.status())

    a.click("Reset")  # t = 0, still paused
    assert a.wait(lambda: d.live.latest.t == 0.0)
    a.tab("Tune")
    a.press_slider(d.gamma.handle, 12.0)  # Γ = 1e12 in the initial transient: the estimator blows up
    assert a.wait(lambda: d.live.latest.scenario.observer.Gamma == (1e12, 1e12))
    b.click("Run")
    for p in (a, b):
        assert p.wait(lambda p=p: "Diverged" in p.status())
        p.page.locator(".mantine-Notification-root").filter(has_text="Simulation diverged").first.wait_for(
            timeout=60_000
        )
    assert "press Reset" in b.status() and d.live.latest.status == "diverged"
    b.click("Reset")
    assert b.wait(lambda: d.live.latest.status == "running" and d.live.latest.t > 0.2)
    assert a.wait(lambda: "real time" in a.status() and "Diverged" not in a.status())
    assert d.live.latest.scenario.observer.Gamma == d.live.loaded.observer.Gamma
    assert a.wait(
        lambda: a.page.get_by_text(d.gamma.label(d.live.loaded.observer.Gamma[0]), exact=True).is_visible(), timeout=5.0
    )


def test_a_measurement_log_opens_scrubs_and_is_re_estimated_on_a_gain_edit(serve, page):
    """Open the synthetic log by upload, play it to its end (θ̂ without a truth line),
    scrub back to 1.5 s, type Γ = 5e4 and play on: θ̂ before 1.5 s is as it was, after
    it re-estimated. Then an observer variant runs beside the main one on the log: each
    θ̂ equals its own scenario's estimate, and the error chart shows the innovation."""
    d = serve(running=False)
    p = page(d)
    p.tab("Record")
    sample = ROOT / "tests" / "data" / "synthetic_log.csv"
    p.page.set_input_files(
        f'[id="file_upload_{uuid_of(d.log_upload)}"]',
        files=[{"name": "synthetic_log.csv", "mimeType": "text/csv", "buffer": sample.read_bytes()}],
    )
    assert p.wait(lambda: "Log" in p.status()), p.page.locator(".mantine-Notification-root").all_inner_texts()
    assert p.page.get_by_role("button", name="Back to the simulated plant").is_visible()
    d.live.set_speed(4.0)
    p.tab("Run")
    p.click("Run")
    end = lambda: d.live.latest.status == "finished" and abs(p.plot(d.p_theta)[0][-1] - 3.0) < 1e-9  # noqa: E731
    assert p.wait(end)
    labels = p.page.evaluate(
        "(id) => window.__viserTestpoints.uplots[id].chart.series.map(s => s.label)", uuid_of(d.p_theta)
    )
    assert labels[:3] == ["t", "θ̂1", "θ̂2"] and "θ1" not in labels  # no truth on a log, nor in its legend
    before = p.plot(d.p_theta)
    p.fill_slider(d.log_time, 1.5)
    assert p.wait(lambda: abs(p.plot(d.p_theta)[0][-1] - 1.5) < 0.011)
    p.tab("Tune")
    p.text_box(d.gamma.box).fill("5e4")
    assert p.wait(lambda: d.live.latest.scenario.observer.Gamma == (5e4, 5e4))
    p.tab("Run")
    p.click("Run")
    assert p.wait(end)
    after = p.plot(d.p_theta)
    k = int(np.searchsorted(before[0], 1.5 + 1e-9))
    assert after[0] == before[0] and after[1][:k] == before[1][:k]
    assert abs(after[1][-1] - before[1][-1]) > 0.01
    # a variant on the log: added with Γ = 5e4 (the log re-runs, flat out back to its end, the
    # edit at 1.5 s kept), then the main Γ set to 5e3 from the log's start (that edit goes)
    p.tab("Tune")
    p.page.get_by_text("Observer variants").first.click()
    p.text_box(d.variant_name).fill("Γ 5e4")
    p.click("Add a variant with these gains")
    assert p.wait(lambda: d.live.latest.variants == ("Γ 5e4",) and end())
    assert [(e.t, e.key) for e in d.live.latest.edits] == [(1.5, "observer.Gamma")]
    d.live.set_from_start(True)
    assert p.wait(lambda: d.live.latest.from_start)
    p.text_box(d.gamma.box).fill("5e3")
    assert p.wait(lambda: d.live.latest.status == "finished" and d.live.latest.edits == ())
    assert d.live.latest.scenario.observer.Gamma == (5e3, 5e3)
    variant = sc.estimate_log(d.live.latest.scenario.variants()[0][1], read_log(sample).measured)
    main = sc.estimate_log(d.live.latest.scenario.main, read_log(sample).measured)
    shown = lambda: p.plot(d.p_theta)  # noqa: E731 (the page's, once the re-run's frames reach it)
    assert p.wait(lambda: end() and len(shown()) == 7 and abs(shown()[1][-1] - main.theta_hat[-1, 0]) < 1e-9)
    data = p.plot(d.p_theta)
    assert data[5][-1] == pytest.approx(variant.theta_hat[-1, 0], rel=1e-9)
    assert data[1][-1] == pytest.approx(main.theta_hat[-1, 0], rel=1e-9)
    assert abs(data[1][-1] - data[5][-1]) > 0.01  # two θ̂ traces
    labels = p.page.evaluate(
        "(id) => window.__viserTestpoints.uplots[id].chart.series.map(s => s.label)", uuid_of(d.p_err)
    )
    assert "Γ 5e4: ‖Y1 − Ŷ1‖" in labels
    p.click("Back to the simulated plant")
    assert p.wait(lambda: "Log" not in p.status())


def test_a_variant_added_from_the_page_runs_beside_the_main_observer(serve, page):
    """Tune → Observer variants: name one and add it with the gains as they are, then
    raise the main Γ: the θ̂ plot holds the variant's θ̂ beside the main one's, equal to
    a run of the variant's own scenario at the same time, and the readouts name it;
    removing it leaves the main observer alone."""
    d = serve(running=False)
    p = page(d)
    p.tab("Tune")
    p.page.get_by_text("Observer variants").first.click()
    p.text_box(d.variant_name).fill("paper gains")
    p.click("Add a variant with these gains")
    assert p.wait(lambda: d.live.latest.variants == ("paper gains",))
    p.text_box(d.gamma.box).fill("5e4")
    assert p.wait(lambda: d.live.latest.scenario.observer.Gamma == (5e4, 5e4))
    d.live.step_once(round(2.0 / d.live.sim.h))
    assert p.wait(lambda: d.live.latest.t >= 2.0 - 1e-9, timeout=60.0)
    p.tab("Run")
    assert p.wait(lambda: len(p.plot(d.p_theta)) == 9 and p.plot(d.p_theta)[0][-1] >= 2.0 - 1e-9)
    data = p.plot(d.p_theta)
    main, variant = np.array(data[2]), np.array(data[7])
    assert np.abs(main - variant).max() > 0.01  # two θ̂ traces: Γ = 5e4 against the paper's 5e3
    own = sc.simulate_scenario(d.live.latest.scenario.variants()[0][1].edits({"run.duration": 2.0}))
    assert variant[-1] == pytest.approx(own.theta_hat[-1, 0], rel=1e-9)
    assert p.page.get_by_text("paper gains").first.is_visible()
    p.tab("Tune")
    p.click("Remove")
    assert p.wait(lambda: d.live.latest.variants == ())


def test_keys_on_a_focused_control_stay_there_and_the_3d_view_keeps_its_own(serve, page):
    """Arrow keys on a focused slider move the slider, not the 3D camera (viser's
    keyboard camera listens on the document); on the 3D view itself they still turn it."""
    d = serve(running=False)
    p = page(d)
    client = next(iter(d.server.get_clients().values()))
    # the page's own camera first (the car from above): until it has reported it, the
    # server holds a default one
    assert p.wait(lambda: np.allclose(client.camera.position, d.model.scene.camera[0], atol=1e-3))
    before = np.array(client.camera.wxyz)
    p.tab("Tune")
    thumb = p.el(d.theta[0]).locator('[role="slider"]')
    thumb.focus()
    start = d.theta[0].value
    for _ in range(8):
        p.page.keyboard.down("ArrowRight")
        p.page.wait_for_timeout(60)
        p.page.keyboard.up("ArrowRight")
    assert p.wait(lambda: d.theta[0].value > start)
    p.page.wait_for_timeout(500)
    assert np.allclose(client.camera.wxyz, before, atol=1e-6), (client.camera.wxyz, before)
    p.page.mouse.click(800, 500)  # the 3D view: its keys turn the camera
    p.page.keyboard.down("ArrowLeft")
    p.page.wait_for_timeout(400)
    p.page.keyboard.up("ArrowLeft")
    assert p.wait(lambda: not np.allclose(client.camera.wxyz, before, atol=1e-6))


def test_on_a_log_the_innovation_plot_a_pin_re_run_from_the_start_record_and_forget(serve, page, tmp_path):
    """On the synthetic log: the scenario line describes the log; the measurement chart is
    the innovation Y − Ŷ per patch, Y against Ŷ its own chart, both scaled without the
    first 0.1 s; a pin, then an edit *from the log's start* at the log's end: the log runs
    again flat out back to its end, with the pin's innovation drawn at once. An edit from
    now at t = 1, a seek to 0.5 and back to 3 keep it (listed in the folder) until *Forget
    edits after t*. The Record tab says how a log is recorded, and Download .rrd gives its
    re-estimation (no truth). A refused typed value puts its box back."""
    from rollobs_app.io.rrd import read as read_recording

    sample = ROOT / "tests" / "data" / "synthetic_log.csv"
    d = serve(running=False, log=sample)
    p = page(d)
    measured = read_log(sample).measured
    line = "synthetic_log.csv: 3.00 s, 3001 samples at 1000 Hz"
    assert p.wait(lambda: line in p.page.inner_text("body").replace("`", ""))
    assert "θ jumps" not in p.page.inner_text("body")  # not the simulated scenario's events
    d.live.set_speed(100.0)
    p.click("Run")
    end = lambda: d.live.latest.status == "finished" and abs(p.plot(d.p_theta)[0][-1] - 3.0) < 1e-9  # noqa: E731
    assert p.wait(end)
    labels = p.page.evaluate(
        "(id) => window.__viserTestpoints.uplots[id].chart.series.map(s => s.label)", uuid_of(d.p_y)
    )
    assert labels[1:5] == ["Y1 − Ŷ1 front", "Y1 − Ŷ1 rear", "Y2 − Ŷ2 front", "Y2 − Ŷ2 rear"]
    t, *innovation = p.plot(d.p_y)[:5]
    ring = d.live.request(lambda r: r.ring.last(len(r.ring)).copy())
    late = np.asarray(t) >= plots.TRANSIENT
    for k, (y, y_hat) in enumerate(
        (("Y1_1", "Y1_hat_1"), ("Y1_2", "Y1_hat_2"), ("Y2_1", "Y2_hat_1"), ("Y2_2", "Y2_hat_2"))
    ):
        want = ring[:, d.live.layout.col[y]] - ring[:, d.live.layout.col[y_hat]]
        np.testing.assert_allclose(np.asarray(innovation[k])[late], want[late], rtol=1e-12)  # drawn as it is
    scale = "([id, key]) => { const s = window.__viserTestpoints.uplots[id].chart.scales[key]; return [s.min, s.max]; }"
    y2 = measured.Y2[measured.t >= plots.TRANSIENT]
    lo, hi = p.page.evaluate(scale, [uuid_of(d.p_measured), "y2"])
    y2_columns = [d.live.layout.col[c] for c in ("Y2_1", "Y2_2", "Y2_hat_1", "Y2_hat_2")]
    early = ring[ring[:, 0] < plots.TRANSIENT][:, y2_columns]
    assert np.abs(early).max() > 10 * max(abs(lo), abs(hi))  # the start transient, which the scale leaves out
    assert lo >= y2.min() - 0.2 * np.ptp(y2) and hi <= y2.max() + 0.2 * np.ptp(y2)  # scaled without it
    # a pin, then Γ ×10 from the log's start, at its end: flat out back to t = 3, the pin drawn
    d.pin_now()
    p.el(d.log_from).click()
    p.page.get_by_role("option", name="from the log's start").click()
    assert p.wait(lambda: d.live.latest.from_start)
    p.tab("Tune")
    p.text_box(d.gamma.box).fill("5e4")
    assert p.wait(lambda: d.live.latest.scenario.observer.Gamma == (5e4, 5e4) and end())
    assert d.live.latest.status == "finished" and not d.live.latest.running
    re_run = sc.estimate_log(d.live.latest.scenario, measured)  # the page shows it once its frames arrive
    assert p.wait(lambda: abs(p.plot(d.p_theta)[1][-1] - re_run.theta_hat[-1, 0]) < 1e-9)
    now = p.plot(d.p_y)
    assert now[0] == t  # the whole log again, at once
    for k in range(4):  # the pin's innovation, the run before the edit's, beside this run's
        np.testing.assert_allclose(np.asarray(now[5 + k])[late], np.asarray(innovation[k])[late], rtol=1e-9)
    assert np.abs(np.asarray(now[1])[late] - np.asarray(now[5])[late]).max() > 1e-3
    # refused: the box shows the value in force again, and says so
    box = p.text_box(d.q.box)
    box.fill("5e99")
    assert p.wait(lambda: box.input_value() == readouts.exact(d.live.latest.scenario.observer.q))
    assert p.wait(lambda: "stays" in " ".join(p.page.locator(".mantine-Notification-root").all_inner_texts()))
    # from now, at t = 1; a seek to 0.5 and back to 3 keeps it; then forget it
    d.live.set_from_start(False)
    p.fill_slider(d.log_time, 1.0)
    assert p.wait(lambda: abs(d.live.latest.t - 1.0) < 1e-9 and not d.live.latest.from_start)
    p.text_box(d.gamma.box).fill("5e3")
    assert p.wait(lambda: [e.key for e in d.live.latest.edits] == ["observer.Gamma"])
    p.fill_slider(d.log_time, 0.5)
    assert p.wait(lambda: abs(d.live.latest.t - 0.5) < 1e-9 and d.live.latest.scenario.observer.Gamma == (5e4, 5e4))
    assert p.wait(lambda: "t = 1.00 s: Gamma = 5e3 (ahead)" in p.page.inner_text("body"))
    p.fill_slider(d.log_time, 3.0)
    assert p.wait(lambda: end() and d.live.latest.scenario.observer.Gamma == (5e3, 5e3))
    p.fill_slider(d.log_time, 0.5)
    assert p.wait(lambda: abs(d.live.latest.t - 0.5) < 1e-9)
    p.click("Forget edits after t")
    assert p.wait(lambda: d.live.latest.edits == () and "No edits on this log" in p.page.inner_text("body"))
    # the Record tab: how a log is recorded; its re-estimation downloaded
    p.tab("Record")
    assert p.page.get_by_text("records its re-estimation").first.is_visible()
    with p.page.expect_download() as dl:
        p.click("Download .rrd")
    path = tmp_path / "estimate.rrd"
    dl.value.save_as(path)
    traj = read_recording(path)
    want = sc.estimate_log(d.live.latest.scenario, measured)
    assert "theta" not in traj.data and traj.t[-1] == pytest.approx(3.0)
    np.testing.assert_allclose(traj.theta_hat[-1], want.theta_hat[-1], rtol=1e-9)


# --- other models of the class: the page is the model's ------------------------------


def _text(p) -> str:
    return p.page.evaluate("document.body.innerText")


def test_the_lugre_wheel_has_its_own_controls_plots_and_scene_and_theta_hat_follows_theta(serve, page):
    """The LuGre quarter car's page: its θ slider, its input's folder, its state's plot,
    one patch's profiles, its 3D wheel. θ edited to 1.5 after the scenario's own change:
    θ̂ in the browser's plot is within 5 % of it 3 s of simulated time later."""
    d = serve("lugre_traction", running=False)  # stepped: the edit lands at t = 4.6 s, in the excited run
    p = page(d)
    steps = lambda seconds: round(seconds / d.live.scenario.numerics.dt)  # noqa: E731
    p.page.wait_for_selector(".uplot canvas")
    assert p.page.locator(".uplot").count() == 6
    assert [h.label for h in d.theta] == ["θ contact"]
    assert d.scene is not None and d.view_btn.visible
    p.tab("Tune")
    assert p.wait(lambda: "Wheel speed U = ωR" in _text(p))
    assert "V [m/s] against its estimate" in _text(p)
    x, *profiles = p.plot(d.p_prof)
    assert len(profiles) == 2  # z and ẑ of the one patch
    d.live.step_once(steps(4.6))  # after the road turned wet
    assert p.wait(lambda: d.live.latest.t >= 4.6 - 1e-9)
    p.fill_slider(d.theta[0], 1.5)
    assert p.wait(lambda: d.live.snapshot().scenario.friction.theta_1[-1][1] == 1.5)  # paused: the next step's
    t_change = d.live.latest.scenario.friction.theta_1[-1][0]
    assert t_change == pytest.approx(4.6)
    d.live.step_once(steps(3.0))
    assert p.wait(lambda: p.plot(d.p_theta)[0][-1] >= t_change + 3.0 - 1e-9, timeout=90.0, step=250)
    t, th, thh = (np.array(a) for a in p.plot(d.p_theta)[:3])
    assert th[-1] == 1.5 and abs(thh[-1] - 1.5) <= 0.05 * 1.5, (th[-1], thh[-1])
    text = readouts.readouts(d.live.latest)
    assert "| contact | 1.500 |" in text and "3D view, from the side: slip v = U − V" in text


def test_a_model_without_a_scene_shows_its_plots_alone(serve, page):
    d = serve("scalar_contact")
    p = page(d)
    p.page.wait_for_selector(".uplot canvas")
    assert d.scene is None and not d.view_btn.visible
    assert p.page.locator(".uplot").count() == 6
    assert p.wait(lambda: d.live.latest.t > 0.5)
    text = readouts.readouts(d.live.latest)
    assert "| contact |" in text and "3D view" not in text
    t, th, thh, *_ = p.plot(d.p_theta)
    assert len(p.plot(d.p_theta)) == 4  # t, θ, θ̂, the pin's θ̂


def test_a_recording_is_replayed_with_its_own_model_and_refused_by_another(serve, page, tmp_path):
    from helpers import rollobs

    from rollobs_app.errors import RecordingError

    rrd = tmp_path / "scalar.rrd"
    r = rollobs("run", "scalar_contact", "--rrd", str(rrd))
    assert r.returncode == 0, r.stderr
    d = serve()  # the paper's scenario: the vehicle's page
    with pytest.raises(RecordingError, match="scalar.rrd: .*serves the single_track model, not 'scalar'"):
        d.open_recording(rrd.read_bytes(), "scalar.rrd")
    replay = serve(None, replay=rrd)  # as `rollobs replay scalar.rrd`: the recording's model
    assert replay.model.name == "scalar" and replay.playback is not None
    p = page(replay)
    p.page.wait_for_selector(".uplot canvas")
    assert p.wait(lambda: len(p.plot(replay.p_theta)[0]) > 10)


def test_the_example_model_file_is_served_with_its_own_plots(serve, page):
    from rollobs_app.scenario import command_line_scenario

    d = serve(command_line_scenario(None, str(ROOT / "examples" / "my_model.py")))
    p = page(d)
    p.page.wait_for_selector(".uplot canvas")
    assert d.scene is None and len(d.theta) == len(d.model.patches)
    assert p.wait(lambda: len(p.plot(d.p_theta)[0]) > 20)
    t, *series = p.plot(d.p_theta)
    assert len(series) == 3 * len(d.model.patches)  # θ, θ̂ and the pin's θ̂ of each patch
    assert p.wait(lambda: d.live.latest.t > 0.5) and np.isfinite(d.live.latest.values("theta_hat")).all()


def test_the_comparison_table_has_a_row_per_observer_and_the_pin_and_downloads(serve, page, tmp_path):
    d = serve(speed=4.0)
    d.live.edit("observer.variant", [{"name": "Γ ×10", "Gamma": [5e4, 5e4]}])
    p = page(d)
    assert p.wait(lambda: d.live.latest.variants == ("Γ ×10",) and d.live.latest.t > 1.0)
    d.pin_now()
    p.page.get_by_text("Comparison table").first.click()
    p.click("Compute the table")
    assert p.wait(lambda: "**pinned**" in d.table_md.content, timeout=120.0)
    body = lambda: p.page.inner_text("body")  # noqa: E731
    assert p.wait(lambda: "Γ ×10" in body() and "phase 2" in body() and "pinned" in body())
    assert [r["observer"] for r in d.table] == ["main", "Γ ×10", "pinned"]
    with p.page.expect_download() as dl:
        p.click("Download table (CSV)")
    path = tmp_path / "table.csv"
    dl.value.save_as(path)
    lines = path.read_text().splitlines()
    assert len(lines) == 4 and lines[0].startswith("observer,status,t_conv_since_change_1")


def test_the_model_error_folder_sets_the_observers_model_alone_as_a_scenario_would(serve, page):
    """σ +20 % in the Model error folder, then a restart: the run equals `rollobs run` of
    the scenario with the same [observer.model], and the plant's series are the exact
    model's."""
    from rollobs_app.scenario.runs import model_error

    d = serve(running=False)
    p = page(d)
    p.tab("Tune")
    p.page.get_by_text("Model error (observer)").first.click()
    p.fill_slider(d.model_error["observer.model_error.sigma"], 20)
    key = "observer.model_error.sigma"
    assert p.wait(lambda: model_error(d.live.latest.scenario, key) == pytest.approx(0.2))
    d.live.restart()
    d.live.step_once(round(2.0 / d.live.scenario.numerics.dt))
    assert p.wait(lambda: d.live.latest.t >= 2.0 - 1e-9)
    sc_now = d.live.latest.scenario
    ring = d.live.request(lambda r: r.ring.last(len(r.ring)).copy())
    lay = d.live.layout
    traj = sc.simulate_scenario(sc_now.edit("run.duration", 2.0))
    exact = sc.simulate_scenario(sc.load(sc.resolve("paper_mu_split")).edit("run.duration", 2.0))
    t = ring[:, 0]
    idx = np.searchsorted(traj.t, t)
    assert np.allclose(traj.t[idx], t, atol=1e-12)
    np.testing.assert_allclose(ring[:, lay.idx("theta_hat")], traj.theta_hat[idx], rtol=1e-9, atol=1e-12)
    # the plant is the exact model's (to the engines' rounding: the exact run is compiled)
    np.testing.assert_allclose(ring[:, lay.idx("X")], exact.X[idx], rtol=1e-12, atol=1e-14)
    assert np.abs(ring[-1, lay.idx("theta_hat")] - exact.theta_hat[idx[-1]]).max() > 1e-3  # the observer is not


def test_variants_come_from_presets_and_are_edited_in_place(serve, page):
    d = serve(running=False)
    p = page(d)
    p.tab("Tune")
    p.page.get_by_text("Observer variants").first.click()
    main = d.live.latest.scenario.observer
    p.click("Γ ×10")
    assert p.wait(lambda: [v.name for v in d.live.latest.scenario.observer.variant] == ["Γ ×10"])
    v = d.live.latest.scenario.observer.variant[0]
    assert v.Gamma == tuple(10 * g for g in main.Gamma) and v.q is None  # the main's gains, Γ ×10
    p.click("q ÷ 3")
    assert p.wait(lambda: len(d.live.latest.scenario.observer.variant) == 2)
    assert d.live.latest.scenario.observer.variant[1].q == pytest.approx(main.q / 3)
    assert p.wait(lambda: d.variant_dd.value == "Γ ×10" and not d.variant_gain["psi"].disabled)
    box = p.text_box(d.variant_gain["psi"])
    box.fill("200")
    box.press("Enter")
    ob = lambda: d.live.latest.scenario.observer  # noqa: E731
    assert p.wait(lambda: ob().variant[0].psi == 200.0)
    assert ob().psi == main.psi and ob().variant[1].psi is None  # the main and the other keep theirs
    assert ob().of(ob().variant[0]).Gamma == tuple(10 * g for g in main.Gamma)
