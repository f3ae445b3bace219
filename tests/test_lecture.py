"""Lecture mode (dashboard/lecture.py): each step stands alone and its sentences and
figures say what its run shows. The figures of every step are checked against the
run's own numbers and against ``rollobs run``'s run of the same script
(``simulate_scenario``); the page is checked at 1600 × 1000 in headless Chromium."""

from __future__ import annotations

import re

import numpy as np
import pytest
from helpers import ROOT, short, wait_for

from rollobs_app.bench.browser import free_port, port_is_free
from rollobs_app.dashboard import lecture as lec
from rollobs_app.dashboard import readouts
from rollobs_app.dashboard.app import Dashboard
from rollobs_app.dashboard.layout import layout
from rollobs_app.dashboard.lecture import STEPS, Run
from rollobs_app.models import DEFAULT, model
from rollobs_app.scenario import load, resolve, simulate_scenario

LAYOUT = layout(model(DEFAULT))  # the vehicle's ring columns
COL = LAYOUT.col

DEADLINE = 120.0  # [s] the most a wait takes on a loaded machine; each returns once its condition holds
FROZEN = "θ̂ frozen: the steering no longer excites the tyres"
SAMPLE = 0.01  # [s] the live ring's sample spacing (PLOT_RATE): its convergence times are on this grid


@pytest.fixture
def lecture(tmp_path):
    """A started lecture-mode dashboard (no browser needed for the runs), stopped after."""
    made = []

    def make(scenario="paper_mu_split", **kw):
        d = Dashboard(scenario, port=free_port(), record_dir=tmp_path, lecture=True, **kw).start()
        made.append(d)
        return d

    yield make
    for d in made:
        port = d.port
        d.stop()
        assert port_is_free(port)


def stopped_at(d: Dashboard, t: float) -> bool:
    """The run has stopped at ``t`` (a lecture step's end)."""
    s = d.live.snapshot()
    return s.status == "finished" and not s.running and s.t == pytest.approx(t, abs=1e-9)


def take(d: Dashboard, step: lec.Step) -> dict:
    """Take ``step`` and let its run reach its end (step 2: press Friction jump now at
    its wait); its figures and the readouts then."""
    sc, _, until = step.script()
    d.lecture_tab.take(step)
    assert wait_for(lambda: stopped_at(d, until), DEADLINE), d.live.snapshot().t
    if step.waits:
        d.lecture_tab.jump()
        assert wait_for(lambda: stopped_at(d, until + lec.AFTER_JUMP), DEADLINE), d.live.snapshot().t
    snap = d.live.snapshot()
    assert snap.window_seconds >= snap.t_end  # the whole run on the plot, from t = 0
    figures = step.figures(d.lecture_tab.run_now())
    return {"figures": figures, "said": step.showed(figures), "readouts": readouts.readouts(snap), "snap": snap}


def reference(step: lec.Step, jump_at: float | None = None) -> dict:
    """``rollobs run``'s run of the step's script (its scenario, timed edits and end; a
    jump at ``jump_at`` for step 2) and its figures."""
    sc, events, until = step.script()
    sc = sc.edits({"run.duration": until + (lec.AFTER_JUMP if jump_at is not None else 0.0)})
    if jump_at is not None:  # "Friction jump now" at the wait: θ halves there (Dashboard._jump_target)
        f = sc.friction
        sc = sc.edits(
            {
                "friction.theta_1": [[0.0, f.theta_1[0][1]], [jump_at, f.theta_1[0][1] / 2]],
                "friction.theta_2": [[0.0, f.theta_2[0][1]], [jump_at, f.theta_2[0][1] / 2]],
            }
        )
    return step.figures(Run.of_trajectory(simulate_scenario(sc, events)))


def close(a, b, rel: float = 0.01) -> bool:
    """Figures alike within ``rel`` (1 %), times within the ring's sample spacing."""
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(close(a[k], b[k], rel) for k in a)
    if isinstance(a, (list, tuple)):
        return len(a) == len(b) and all(close(x, y, rel) for x, y in zip(a, b))
    if a is None or b is None or isinstance(a, str):
        return a == b
    return abs(a - b) <= max(rel * abs(b), 1.1 * SAMPLE, 1e-12)


# --- the scripts: pure logic ---------------------------------------------------------------
@pytest.mark.unit
def test_each_step_starts_from_its_scenario_and_gamma_x10_is_ten_times_the_scenarios():
    """A step's t = 0 scenario is its bundled file with the step's own changes, the same
    each time it is built; "Γ ×10" is ten times the file's Γ, not the Γ of a run before."""
    paper = load(resolve("paper_mu_split"))
    gamma = next(s for s in STEPS if s.title.startswith("4."))
    first, again = gamma.scenario(), gamma.scenario()
    assert first == again
    (variant,) = first.observer.variant
    assert first.observer.Gamma == paper.observer.Gamma
    assert first.observer.of(variant).Gamma == (10 * paper.observer.Gamma[0], 10 * paper.observer.Gamma[1])
    kill = next(s for s in STEPS if s.title.startswith("3."))
    sc, events, until = kill.script()
    assert sc == paper and until == paper.run.duration
    (ev,) = events
    assert ev.t == lec.KILL_AT and ev.step == round(lec.KILL_AT / paper.numerics.dt) and ev.key == "steering.front"
    jump = next(s for s in STEPS if s.waits)
    sc, events, until = jump.script()
    assert until == lec.WAIT_AT and not events and len(sc.friction.theta_1) == len(sc.friction.theta_2) == 1
    # the sentences name the scenario's own values
    for step in STEPS:
        text = step.text()
        assert "{" not in text, text
    assert "5e3" in gamma.text() and "5e4" in gamma.text()


@pytest.mark.unit
def test_the_figures_lines_say_the_figures_they_are_given():
    """The line under a step's sentences formats its figures; a phase not converged
    says "not yet"."""
    t = np.arange(0.0, 10.0, 0.01)
    theta = np.where(t[:, None] < 5.0, [[1.2, 0.8]], [[0.6, 0.4]])
    theta_hat = theta.copy()
    theta_hat[t < 1.5] = 0.0
    theta_hat[(t >= 5.0) & (t < 7.25)] = [1.2, 0.8]
    run = Run(t, theta, theta_hat, np.ones_like(t), np.ones_like(t), {}, load(resolve("paper_mu_split")))
    f = lec._jump_figures(run)
    assert f["settled"] == pytest.approx(1.5) and f["t_jump"] == pytest.approx(5.0)
    assert f["after_jump"] == pytest.approx(2.25)
    assert lec._jump_showed(f) == (
        "θ̂ is within 2 % of θ from t = 1.50 s on; after the jump at t = 5.00 s, within 2 % again: 2.25 s later."
    )
    never = Run(t, theta, np.where(t[:, None] < 5.0, theta, 0.0), run.norm_err, run.pe, {}, run.scenario)
    assert lec._jump_figures(never)["after_jump"] is None
    assert lec._jump_showed(lec._jump_figures(never)).endswith("within 2 % again: not yet.")


@pytest.mark.unit
def test_a_played_script_applies_its_edits_at_their_steps_and_stops_at_its_end():
    """``LiveRun.play``: a fresh run whose timed edit applies at its own step (and is
    among the run's events, as a recording's), stopping at ``until``; a Step stops
    there too; Run at the end goes on."""
    from rollobs_app.core.problem import Event
    from rollobs_app.dashboard.live import LiveRun

    sc = short(base="paper_mu_split", duration=1.0, fine=True, edits={"numerics.engine": "numpy"})
    edit = Event(0.2, 200, "observer.Gamma", [5e4, 5e4])
    with LiveRun(sc, running=False, speed=20.0) as run:
        run.step_once(50)
        run.play(sc, "script", [edit], until=0.3)
        assert run.snapshot().t == 0.0 and run.snapshot().t_end == pytest.approx(0.3)
        run.run()
        assert wait_for(lambda: run.snapshot().status == "finished", DEADLINE)
        s = run.snapshot()
        assert s.t == pytest.approx(0.3) and not s.running and s.scenario.observer.Gamma == (5e4, 5e4)
        assert [(e.step, e.key) for e in run.request(lambda r: r.events)] == [(200, "observer.Gamma")]
        rows, _ = run.request(LiveRun.ring_rows)
        t = rows[:, 0]  # the ring's times: the run went from 0 to 0.3 without a gap
        assert t[0] == 0.0 and t[-1] == pytest.approx(0.3) and np.allclose(np.diff(t), SAMPLE)
        # θ̂ at 0.3 s as ``rollobs run`` gives it with the edit at its step, not without it
        thh = rows[-1, [COL["theta_hat_1"], COL["theta_hat_2"]]]
        with_edit, without = (
            simulate_scenario(sc.edits({"run.duration": 0.3}), events).theta_hat[-1] for events in ([edit], [])
        )
        np.testing.assert_allclose(thh, with_edit, rtol=1e-9, atol=1e-12)
        assert np.abs(with_edit - without).max() > 1e-5  # (7.8e-4 here: far beyond the 1e-9 above)
        run.until(0.35)
        run.step_once(1000)  # a long Step stops at the new end
        assert run.snapshot().t == pytest.approx(0.35)
        run.run()  # on past it
        assert wait_for(lambda: run.snapshot().t > 0.4, DEADLINE)


# --- every step's run, headless ---------------------------------------------------------------
def check_claims(step: lec.Step, got: dict) -> None:
    """What the step's sentences claim, against its run's own numbers."""
    f, said, text = got["figures"], got["said"], got["readouts"]
    n = int(step.title[0])
    if n in (1, 2):  # θ̂ finds θ, then the new θ after the jump; the readout gives the same time
        assert f["settled"] is not None and f["after_jump"] is not None, f
        assert f"again: {f['after_jump']:.2f} s later" in said, said
        assert f"converged **{f['after_jump']:.2f} s** after the friction change at t = {f['t_jump']:.2f} s" in text
        assert f["t_jump"] == pytest.approx(5.0 if n == 1 else lec.WAIT_AT + SAMPLE)
    elif n == 3:  # θ̂ found θ; then, without excitation, it does not follow the jump: frozen
        assert f["settled"] is not None and f["settled"] < lec.KILL_AT, f
        assert f["after_jump"] is None and min(f["error"]) > 50.0, f
        assert lec.KILL_AT < f["pe_low_since"] < f["t_jump"], f
        assert FROZEN in text, text
        assert f"off by {f['error'][0]:+.0f} %" in said
    elif n == 4:  # the variant with ten times Γ converges sooner, after the start and the jump
        (a0, b0), (a1, b1) = f["settled"], f["after_jump"]
        assert None not in (a0, b0, a1, b1) and b0 < a0 and b1 < a1, f
        assert f["gamma_variant"] == 10 * f["gamma"]
        assert f"{a1:.2f} s later with Γ = 5e3, {b1:.2f} s later with Γ = 5e4" in said, said
    elif n == 5:  # θ̂ the same with and without the mismatch; the state estimate off
        a, b = f["norm_err"]
        assert f["theta_gap"] <= 1e-9 and a > 10 * b, f
    elif n == 6:  # states accurate, θ̂ biased
        assert all(abs(x) > 5.0 for x in f["bias"]) and f["norm_err"] < 5.0, f
        assert f"{f['bias'][0]:+.0f} % (front)" in said
    elif n == 7:  # σ +20 %: θ̂ at 1/1.2 of θ, about 17 % low; the mass +20 %, and the exact model: right
        stiff, mass, exact = f["stiffness +20 %"], f["mass +20 %"], f["exact"]
        assert all(abs(b - 100 * (1 / 1.2 - 1)) < 1.0 for b in stiff), f
        assert all(abs(b) < 1.0 for b in mass + exact), f
        assert f"stiffness +20 % {stiff[0]:+.1f} %, {stiff[1]:+.1f} %" in said, said


@pytest.mark.integration
def test_every_step_shows_what_its_sentences_say_and_rollobs_run_agrees(lecture):
    """Each step run to its end: each claim of its sentences holds on its run's figures,
    the line under them states those figures, and ``rollobs run`` of the same script
    gives the same figures (to the live ring's 10 ms sampling)."""
    d = lecture(speed=100.0)
    for step in STEPS:
        got = take(d, step)
        check_claims(step, got)
        ref = reference(step, jump_at=lec.WAIT_AT if step.waits else None)
        if step.waits:  # the live jump comes after the sample at the wait: one sample later
            ref["t_jump"] += SAMPLE
        assert close(got["figures"], ref), (step.title, got["figures"], ref)


@pytest.mark.integration
def test_steps_in_any_order_or_repeated_give_the_same_figures(lecture):
    """The orders 1→7, 7→1 and 3→4→5, and a step taken twice, give each step the same
    figures as taken alone (within 1 %); no step leaves a pin or a variant to the next."""
    d = lecture(speed=100.0)
    alone = {}
    for step in STEPS:
        d2 = lecture(speed=100.0)
        alone[step.title] = take(d2, step)["figures"]
        d2.stop()
    orders = (STEPS, STEPS[::-1], STEPS[2:5], (STEPS[3], STEPS[3]))
    for order in orders:
        for step in order:
            d.pin_now()  # a pin of the run before: the step clears it
            got = take(d, step)
            assert d.pin is None
            names = tuple(v.name for v in got["snap"].scenario.observer.variant)
            assert names == tuple(v.name for v in step.scenario().observer.variant)
            assert close(got["figures"], alone[step.title]), (step.title, got["figures"], alone[step.title])


@pytest.mark.integration
def test_a_step_taken_on_a_measurement_log_runs_on_the_simulated_plant(lecture):
    """A log open (here from the start) is left for the step's own run on the plant."""
    d = lecture(speed=100.0, log=ROOT / "tests" / "data" / "synthetic_log.csv")
    assert d.live.snapshot().mode == "log"
    got = take(d, STEPS[0])
    assert got["snap"].mode == "live" and got["snap"].truth and d.live.log is None
    check_claims(STEPS[0], got)


@pytest.mark.integration
def test_the_lecture_controls_pause_step_restart_and_run_on(lecture):
    """Pause stops time, Step advances one plot frame, Restart takes the step afresh
    from t = 0; at its end the run stops, and Run goes on past it."""
    d = lecture(speed=1.0)
    tab = d.lecture_tab
    tab.take(STEPS[0])
    assert wait_for(lambda: d.live.latest.t > 0.05, DEADLINE)
    tab.control("Pause")
    t = d.live.snapshot().t
    assert not d.live.snapshot().running and d.live.snapshot().t == t
    tab.control("Step")
    assert d.live.snapshot().t == pytest.approx(t + SAMPLE)
    run_id = d.live.snapshot().run_id
    tab.control("Restart")
    s = d.live.snapshot()
    assert s.run_id != run_id and s.t < 0.5 and s.t_end == pytest.approx(10.0)
    d.live.set_speed(100.0)
    assert wait_for(lambda: stopped_at(d, 10.0), DEADLINE)
    assert "stopped at its end" in readouts.status(d.live.snapshot())
    assert d.live.snapshot().window_seconds == 10.0  # the whole step on the plot
    tab.control("Run")  # on past the end
    assert wait_for(lambda: d.live.snapshot().t > 10.05, DEADLINE)


# --- the page ---------------------------------------------------------------------------
@pytest.fixture(scope="module")
def browser():
    from playwright.sync_api import sync_playwright

    from rollobs_app.bench import browser as chromium

    reason = chromium.unavailable()
    if reason:
        pytest.skip(reason)
    with sync_playwright() as p:
        b = chromium.launch(p)
        yield b
        b.close()


CHART = "(id) => window.__viserTestpoints.uplots[id].chart"
# per chart: its box, the fonts of its ticks and axis labels (uPlot keeps [font, px]),
# the px of its legend's and title's text, whether the legend starts below the canvas,
# and each axis's room against the widest of its tick labels (uPlot's own strings)
MEASURE = """(id) => {
  const entry = window.__viserTestpoints.uplots[id];
  if (!entry || !entry.chart.root.isConnected) return {visible: false};  // a hidden chart is not on the page
  const u = entry.chart, r = u.root.getBoundingClientRect();
  const ctx = document.createElement("canvas").getContext("2d");
  const axes = u.axes.filter(a => a.show !== false && a._show !== false).map(a => {
    ctx.font = a.font[0];
    const widest = Math.max(0, ...(a._values || []).map(v => ctx.measureText(String(v)).width));
    ctx.font = a.labelFont[0];
    const label = a.label ? ctx.measureText(a.label).width : 0;
    return {side: a.side, font: a.font[1], labelFont: a.labelFont[1], size: a._size, widest,
            ticks: (a.ticks && a.ticks.size) || 0, gap: a.gap || 0, label};
  });
  const px = s => parseFloat(getComputedStyle(s).fontSize);
  const legend = u.root.querySelector(".u-legend"), title = u.root.querySelector(".u-title");
  const canvas = u.root.querySelector(".u-wrap").getBoundingClientRect();
  return {left: r.left, right: r.right, top: r.top, bottom: r.bottom, visible: u.root.checkVisibility(),
          width: u.bbox.width / devicePixelRatio, height: u.bbox.height / devicePixelRatio, axes,
          legend: px(legend.querySelector(".u-label") || legend), title: title ? px(title) : 99,
          legendBelow: legend.getBoundingClientRect().top >= canvas.bottom - 0.5};
}"""
PINNED = """() => [...document.querySelectorAll('.u-legend .u-series')]
  .filter(e => e.checkVisibility() && e.textContent.includes('pinned')).length"""
SCROLLS = """() => [...document.querySelectorAll('.mantine-ScrollArea-viewport')]
  .filter(e => e.checkVisibility()).map(e => e.scrollHeight - e.clientHeight)"""


@pytest.mark.browser
def test_a_step_on_a_1600_by_1000_screen(lecture, browser):
    """Every step at 1600 × 1000: its sentences, figures, readouts and its three charts
    on the screen without scrolling; chart text at 14 px or more, every tick label
    within its axis's room and every axis label within the chart, the legend below
    the canvas; the 3D view toggles on and off again, and the charts come back to the
    width they had. The Lecture tab's Pause, Step and Restart drive the run."""
    from rollobs_app.bench.browser import dismiss_notifications, open_page
    from rollobs_app.dashboard.guard import uuid_of

    d = lecture(speed=50.0)
    ctx, page = open_page(browser, d, (1600, 1000))
    try:
        page.get_by_role("tab", name="Lecture").first.click()

        def holds(pred, timeout: float = DEADLINE) -> bool:  # the page's own wait between polls
            return wait_for(pred, timeout, 0.05, sleep=lambda s: page.wait_for_timeout(1000 * s))

        status = lambda: page.locator("h3", has_text="t = ").first.locator("xpath=..").inner_text()  # noqa: E731
        assert holds(lambda: "paused" in status() and "t = 0.00 s" in status())  # lecture mode waits at t = 0
        assert not d.live.snapshot().running

        def charts():
            out = {}
            for name, h in zip(d.plots.NAMES, d.plots):
                m = page.evaluate(MEASURE, uuid_of(h))
                if m["visible"]:
                    out[name] = m
            return out

        assert holds(lambda: set(charts()) == set(STEPS[0].plots))  # before any step: the first's charts
        assert max(page.evaluate(SCROLLS)) <= 1  # and nothing to scroll
        for step in STEPS:
            run_id = d.live.snapshot().run_id
            d.pin_now()  # a pin of the run before: the step clears it, traces and legend entries
            page.get_by_role("button", name=step.title).click()
            _, _, until = step.script()
            assert holds(lambda until=until, run_id=run_id: d.live.latest.run_id != run_id and stopped_at(d, until))
            if step.waits:
                page.get_by_role("button", name="Friction jump now", exact=True).click()
                assert holds(lambda until=until: stopped_at(d, until + lec.AFTER_JUMP))
            said = step.showed(step.figures(d.lecture_tab.run_now()))
            line = page.locator("p", has_text="This run:").first
            assert holds(lambda said=said, line=line: said in " ".join(line.inner_text().split()), 30), said
            assert d.pin is None and page.evaluate(PINNED) == 0
            if step.title.startswith("3."):  # the page says θ̂ is frozen
                assert page.get_by_text(FROZEN).first.is_visible()
            assert "stopped at its end" in status()
            dismiss_notifications(page)
            assert max(page.evaluate(SCROLLS)) <= 1, (step.title, page.evaluate(SCROLLS))  # nothing to scroll
            for where in (line, page.get_by_text("θ (true)").first):
                box = where.bounding_box()
                assert box is not None and box["y"] + box["height"] <= 1000, (step.title, box)
            shown = charts()
            assert set(shown) == set(step.plots), (step.title, set(shown))
            for name, m in shown.items():
                assert m["bottom"] <= 1000 and m["right"] <= 1600 and m["left"] >= 0, (step.title, name, m)
                assert m["legend"] >= 14 and m["title"] >= 14 and m["legendBelow"], (step.title, name, m)
                for a in m["axes"]:
                    assert a["font"] >= 14 and a["labelFont"] >= 14, (name, a)
                    room = a["size"] - a["ticks"] - a["gap"]
                    if a["side"] in (1, 3):  # a y axis: its widest tick label fits beside the ticks
                        assert a["widest"] <= room, (step.title, name, a)
                    else:  # the x axis: its label fits the chart's width
                        assert a["label"] <= m["width"], (step.title, name, a)

        wide = charts()["theta"]["left"]
        box = page.get_by_label("Show the 3D view")
        box.check()
        assert holds(lambda: charts()["theta"]["left"] > wide + 300, 30)
        assert max(page.evaluate(SCROLLS)) <= 1
        box.uncheck()
        assert holds(lambda: abs(charts()["theta"]["left"] - wide) < 2, 30)

        # the Lecture tab's own run controls
        visible = lambda name: page.locator("button:visible", has_text=re.compile(f"^{name}$")).first  # noqa: E731
        visible("Restart").click()
        assert holds(lambda: d.live.latest.running)
        visible("Pause").click()
        assert holds(lambda: not d.live.latest.running)
        t = d.live.snapshot().t
        visible("Step").click()
        assert holds(lambda: d.live.latest.t == pytest.approx(t + SAMPLE), 30)
        assert holds(lambda: f"t = {t + SAMPLE:.2f} s" in status(), 30)
    finally:
        ctx.close()


@pytest.mark.integration
def test_the_wheels_steps_show_what_their_sentences_say_and_rollobs_run_agrees(lecture):
    """The LuGre quarter car's lecture: θ̂ finds the dry road and the wet one; on gentle
    braking the PE level stays below its threshold and the readout says θ̂ is frozen."""
    d = lecture("lugre_traction", speed=100.0)
    assert [b.label for b in d.lecture_tab.buttons] == [s.title for s in lec.WHEEL_STEPS]
    wet, braking = lec.WHEEL_STEPS
    got = take(d, wet)
    f = got["figures"]
    assert f["settled"] is not None and f["after_jump"] is not None and f["t_jump"] == pytest.approx(4.0), f
    assert f"again: {f['after_jump']:.2f} s later" in got["said"]
    assert f"converged **{f['after_jump']:.2f} s** after the friction change at t = 4.00 s" in got["readouts"]
    assert close(f, reference(wet))
    got = take(d, braking)
    f = got["figures"]
    assert f["settled"] is None and f["pe_low_since"] is not None and f["pe_low_since"] <= 1.0, f
    assert abs(f["error"][0]) > 50.0 and "θ̂ frozen: the slip no longer excites the tyre" in got["readouts"]
    assert close(f, reference(braking))
