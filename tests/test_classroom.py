"""A classroom (docs/classroom.md, issue 24): one presenter, viewers, private runs.

The browser test takes the issue's "done when" in real headless Chromium; the forged
edits come from a light websocket client that speaks viser's protocol
(``bench/load.py``), as a hostile page would; the fork is held to the bit."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from helpers import wait_for

from rollobs_app import scenario as sc
from rollobs_app.bench.browser import free_port
from rollobs_app.cli import dashboard as cli_dashboard
from rollobs_app.dashboard import classroom
from rollobs_app.dashboard.app import Dashboard
from rollobs_app.dashboard.guard import _input_handles, uuid_of
from rollobs_app.dashboard.live import LiveRun

DEADLINE = 60.0  # [s] a wait's most, on a loaded machine; each returns as soon as it holds
ROOT = Path(__file__).resolve().parent.parent


def short(seconds: float = 3.0):
    paper = sc.load(sc.resolve("paper_mu_split"))
    return paper.edit("run.duration", seconds)


@pytest.mark.unit
def test_a_fork_goes_on_as_its_run_would_to_the_bit(tmp_path):
    """``LiveRun.fork``: the copy and the run it came from, stepped alike, give the same
    rows; an edit of one does not reach the other."""
    run = LiveRun(short(), running=False, record_dir=tmp_path).start()
    try:
        run.edit("friction.theta_1", 1.7)
        run.step_once(700)
        run.snapshot()
        copy = run.fork(record_dir=tmp_path)
        try:
            assert copy.snapshot().t == run.snapshot().t
            for r in (run, copy):
                r.step_once(900)
            a, b = run.request(lambda r: r.ring_rows()), copy.request(lambda r: r.ring_rows())
            assert len(a[0]) == len(b[0]) > 0
            np.testing.assert_array_equal(a[0], b[0])
            copy.edit("observer.Gamma", [5e4, 5e4])
            copy.step_once(400)
            assert copy.snapshot().scenario.observer.Gamma == (5e4, 5e4)
            assert run.snapshot().scenario.observer.Gamma != (5e4, 5e4)
        finally:
            copy.stop()
    finally:
        run.stop()


@pytest.mark.unit
def test_the_command_line_knows_the_classrooms_cap():
    assert cli_dashboard.MAX_PRIVATE == classroom.MAX_PRIVATE


@pytest.mark.integration
def test_serve_on_a_classroom_prints_the_viewers_and_the_presenters_urls():
    proc = subprocess.Popen(
        [sys.executable, "-m", "rollobs_app", "serve", "--classroom", "--paused", "--port", str(free_port())],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
    )
    try:
        first, second = proc.stdout.readline(), proc.stdout.readline()
    finally:
        proc.terminate()
        proc.wait(30)
    assert first.startswith("rollobs dashboard: http://127.0.0.1:")
    viewers = first.split()[2]
    assert f"pages opened at {viewers} are viewers" in second
    assert f"{viewers}/?token=" in second


@pytest.mark.integration
def test_classroom_and_viewers_can_control_are_refused_together():
    r = subprocess.run(
        [sys.executable, "-m", "rollobs_app", "serve", "--classroom", "--viewers-can-control"],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=120,
    )
    assert r.returncode != 0
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "--classroom and --viewers-can-control" in lines[0], r.stderr


@pytest.fixture
def room(tmp_path):
    made = []

    def make(**kw):
        d = Dashboard(short(8.0), port=free_port(), running=False, record_dir=tmp_path, classroom=True, **kw)
        made.append(d.start())
        return d

    yield make
    for d in made:
        d.stop()


def _page_of(d: Dashboard, role: str):
    pages = [p for p in list(d.classroom.pages.values()) if p.role == role]
    return pages[0] if len(pages) == 1 else None


@pytest.mark.integration
def test_a_viewer_forging_edits_changes_nothing_and_is_logged_once(room, capsys):
    """A light websocket client (no token: a viewer) sends the presenter's controls'
    updates, a map start and an upload: the server refuses each, the run is as it was,
    and the browser is logged once."""
    from rollobs_app.bench.load import WireClient

    d = room()
    with WireClient(d.url) as first:
        assert wait_for(lambda: _page_of(d, "viewer") is not None, DEADLINE)
        # a presenter, as the page's snippet makes one: the URL's token typed into its box
        first.update(uuid_of(_page_of(d, "viewer").token_box), value=d.classroom.token)
        assert wait_for(lambda: _page_of(d, "presenter") is not None, DEADLINE)
        with WireClient(d.url) as forger:
            assert wait_for(lambda: _page_of(d, "viewer") is not None, DEADLINE)
            presenter, forger_id = _page_of(d, "presenter"), _page_of(d, "viewer").client.client_id
            before = d.live.snapshot()
            refused = d.guard.refused
            for _ in range(2):  # the same forgery twice: refused twice, logged once
                forger.update(uuid_of(presenter.theta[0]), value=3.5)
                forger.update(uuid_of(presenter.gamma.box), value="1e9")
                forger.click(uuid_of(presenter.run_buttons), "Run")
                forger.click(uuid_of(presenter.map_tab.compute_btn))
                forger.upload(uuid_of(presenter.upload), "x.rrd", b"\0" * 100)
            assert wait_for(lambda: d.guard.refused >= refused + 8, DEADLINE)
            after = d.live.snapshot()
            assert after.t == before.t == 0.0 and not after.running
            assert after.scenario == before.scenario
            assert not presenter.map_tab.busy and presenter.playback is None
            # a viewer's own page has no control that changes the run
            mine = _page_of(d, "viewer")
            labels = {h.label for h in _input_handles(mine.gui).values()}
            assert labels == {"Try it yourself", "token"}, labels
            assert not _input_handles(d.server.gui)  # and the shared GUI has none at all
    lines = [line for line in capsys.readouterr().err.splitlines() if f"refused browser {forger_id}'s" in line]
    assert len(lines) == 1 and "an unknown control" in lines[0], lines  # not on its page: unknown to it


@pytest.mark.integration
def test_private_runs_are_capped_and_end_with_their_page(room):
    from rollobs_app.bench.load import WireClient

    d = room(max_private=1)
    with WireClient(d.url) as a, WireClient(d.url) as b:
        assert wait_for(lambda: d.classroom.counts()["viewer"] == 2, DEADLINE)
        pages = list(d.classroom.pages.values())
        a_id = next(cid for cid, p in d.classroom.pages.items() if p is pages[0])
        d.classroom.fork(pages[0].client)
        assert wait_for(lambda: d.classroom.counts()["private"] == 1, DEADLINE)
        run = d.classroom.private[a_id]
        assert run.alive and run is not d.live
        d.classroom.fork(pages[1].client)  # over the cap: refused, and said to that page
        assert wait_for(lambda: any(t == "No private run free" for t, _ in a.notifications + b.notifications), DEADLINE)
        assert d.classroom.counts()["private"] == 1
        assert "1 with a private run (at most 1)" in d.classroom.line()
    assert wait_for(lambda: not d.classroom.pages, DEADLINE)  # both pages closed
    assert not d.classroom.private and wait_for(lambda: not run.alive, DEADLINE)


@pytest.mark.integration
@pytest.mark.filterwarnings("ignore:Queued a GuiUpdateMessage on a closed connection")  # ("Cancelled." to a gone page)
def test_a_presenters_map_stops_when_its_page_closes(room):
    """The presenter starts a tuning map and closes the page: the map is cancelled, not
    left computing for a browser that is gone."""
    from rollobs_app.bench.load import WireClient

    d = room()
    with WireClient(d.url) as browser:
        assert wait_for(lambda: _page_of(d, "viewer") is not None, DEADLINE)
        browser.update(uuid_of(_page_of(d, "viewer").token_box), value=d.classroom.token)
        assert wait_for(lambda: _page_of(d, "presenter") is not None, DEADLINE)
        presenter = _page_of(d, "presenter")
        browser.click(uuid_of(presenter.map_tab.compute_btn))
        assert wait_for(lambda: presenter.map_tab.busy, DEADLINE)
    assert wait_for(lambda: not d.classroom.pages, DEADLINE)
    assert wait_for(lambda: not presenter.map_tab.busy, DEADLINE)
    assert presenter.map_tab.map is None and presenter.map_tab.status_md.content == "Cancelled."


@pytest.mark.browser
def test_a_presenter_and_a_viewer_in_chromium(room, tmp_path):
    """The issue's test: the viewer sees the presenter's θ edit within a second of the
    run, has no enabled control that changes it, and its own run, forked from the
    lecture, goes its own way when it edits Γ while the lecture's run stays as it was."""
    pytest.importorskip("playwright.sync_api")
    from playwright.sync_api import sync_playwright

    from rollobs_app.bench import browser as chromium

    if chromium.unavailable():
        pytest.skip(chromium.unavailable())
    d = room()
    wait = lambda pred, page: wait_for(pred, DEADLINE, 0.05, sleep=lambda s: page.wait_for_timeout(s * 1000))  # noqa: E731
    with sync_playwright() as p:
        b = chromium.launch(p)
        try:
            ctx_p = b.new_context(viewport={"width": 1600, "height": 1000})
            ctx_v = b.new_context(viewport={"width": 1600, "height": 1000})
            pres, view = ctx_p.new_page(), ctx_v.new_page()
            view.goto(d.url)
            view.get_by_role("tab", name="Watch").first.wait_for(timeout=DEADLINE * 1000)
            pres.goto(d.presenter_url)
            pres.get_by_role("tab", name="Tune").first.wait_for(timeout=DEADLINE * 1000)
            assert wait(lambda: d.classroom.counts() == {"presenter": 1, "viewer": 1, "private": 0}, pres)
            presenter, viewer = _page_of(d, "presenter"), _page_of(d, "viewer")
            assert wait(lambda: "Classroom: 1 viewer connected, 0 with a private run" in pres.inner_text("body"), pres)

            # the viewer's page: no slider, no dropdown, no button that changes the run
            assert view.locator('[role="slider"]').count() == 0
            assert view.get_by_role("tab", name="Tune").count() == 0
            buttons = view.locator(".mantine-Button-root:not([disabled])").all_inner_texts()
            viewers_own = {"Save Canvas", "Reset View", "Reset Panel Layout"}  # viser's settings menu: this page's view
            assert [t.strip() for t in buttons if t.strip() and t.strip() not in viewers_own] == ["Try it yourself"]
            for kind in ("Select", "TextInput", "NumberInput", "Checkbox", "Switch"):  # none on screen
                assert view.locator(f"input.mantine-{kind}-input:visible").count() == 0, kind

            # the presenter types θ1 = 2.5 on its page; one second of the run later the
            # viewer's θ chart holds it
            pres.get_by_role("tab", name="Tune").first.click()
            box = pres.locator(f'[id="{uuid_of(presenter.theta[0])}"]').locator("xpath=..")
            box = box.locator("input.mantine-NumberInput-input")
            box.fill("2.5")
            box.press("Enter")
            assert wait(lambda: d.live.snapshot().scenario.friction.schedules[0][-1][1] == 2.5, pres)
            d.live.step_once(round(1.0 / d.live.snapshot().scenario.numerics.dt))  # 1 s of the run, then paused
            assert wait(lambda: not d.live.latest.running and d.live.latest.t >= 0.999, pres)

            def theta_seen():
                data = view.evaluate(
                    "(id) => { const u = window.__viserTestpoints.uplots[id].chart; "
                    "return u.data.map(a => Array.from(a)); }",
                    uuid_of(viewer.p_theta),
                )
                t, theta1 = np.array(data[0]), np.array(data[1])
                return len(t) and t[-1] <= 1.0 + 1e-9 and np.any(np.isclose(theta1, 2.5))

            assert wait(theta_seen, view)

            # try it yourself: the viewer's own run, from the lecture as it is
            lecture_before = d.live.request(lambda r: r.ring_rows())[0]
            view.get_by_role("button", name="Try it yourself").click()
            view.get_by_role("tab", name="Tune").first.wait_for(timeout=DEADLINE * 1000)
            assert wait(lambda: _page_of(d, "private") is not None, view)
            mine = _page_of(d, "private")
            assert "Classroom: 1 viewer connected, 1 with a private run" in wait_text(pres, "1 with a private run")
            view.get_by_role("tab", name="Tune").first.click()
            gamma = (
                view.locator(f'label[for="{uuid_of(mine.gamma.box)}"]')
                .locator("xpath=ancestor::div[.//input][1]")
                .locator("input")
                .first
            )
            gamma.fill("30")
            assert wait(lambda: mine.live.snapshot().scenario.observer.Gamma[0] == 30.0, view)
            t_fork = lecture_before[-1, 0]
            assert mine.live.latest.t == t_fork and not mine.live.latest.running  # as the lecture: paused
            view.get_by_role("tab", name="Run").first.click()
            view.get_by_role("button", name="Run", exact=True).first.click()
            assert wait(lambda: mine.live.latest.t > t_fork + 2.0, view)
            lay = d.live.layout
            ours = mine.live.request(lambda r: r.ring_rows())[0]
            # the same run until the fork, then its own: θ̂ 2 s on is far from the lecture's
            np.testing.assert_array_equal(ours[: len(lecture_before)], lecture_before)
            theta_hat = ours[:, lay.idx("theta_hat")]
            at = np.searchsorted(ours[:, 0], t_fork + 2.0)
            d.live.step_once(round(2.0 / d.live.snapshot().scenario.numerics.dt))
            assert wait(lambda: not d.live.latest.running and d.live.latest.t >= t_fork + 2.0 - 1e-9, view)
            lecture = d.live.request(lambda r: r.ring_rows())[0]
            at_l = np.searchsorted(lecture[:, 0], ours[at, 0])
            assert lecture[at_l, 0] == ours[at, 0]
            assert np.max(np.abs(theta_hat[at] - lecture[at_l, lay.idx("theta_hat")])) > 1e-3
            # the lecture's run: as it was (its Γ, its rows up to the fork)
            assert d.live.snapshot().scenario.observer.Gamma == short(8.0).observer.Gamma
            np.testing.assert_array_equal(lecture[: len(lecture_before)], lecture_before)
            view.screenshot(path=str(tmp_path / "private.png"))
            pres.screenshot(path=str(tmp_path / "presenter.png"))

            # back to the lecture: the private run ends, the page watches again
            view.get_by_role("button", name="Back to the lecture").click()
            view.get_by_role("tab", name="Watch").first.wait_for(timeout=DEADLINE * 1000)
            assert wait(lambda: not d.classroom.private and not mine.live.alive, view)
        finally:
            b.close()


def wait_text(page, text: str) -> str:
    wait_for(lambda: text in page.inner_text("body"), DEADLINE, 0.05, sleep=lambda s: page.wait_for_timeout(s * 1000))
    return page.inner_text("body")


@pytest.mark.integration
def test_the_classroom_bench_section_measures_each_row(tmp_path):
    """`rollobs bench --quick --only classroom`: a row per room asked, the lecture seen
    running, the private runs' figures only where there are private runs, bytes sent to
    the viewers that watch. No timing assertion: the figures are the bench's."""
    import json

    out = tmp_path / "bench.json"
    cmd = [sys.executable, "-m", "rollobs_app", "bench", "--quick", "--json", str(out), "--only", "classroom"]
    done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=1200)
    assert done.returncode == 0, done.stderr[-2000:]
    (table,) = [t for t in json.loads(out.read_text())["tables"] if t["key"] == "classroom"]
    rows = table["rows"]
    assert [(r["viewers"], r["private runs"]) for r in rows] == [(0, 0), (3, 0), (3, 1)]
    from rollobs_app.bench.classroom import PRIVATE_GAP, SENT, SLOWEST

    for r in rows:
        assert r["lecture real-time factor"] > 0 and r["server CPU [cores]"] > 0
        assert (r[SLOWEST] is None) == (r["private runs"] == 0) == (r[PRIVATE_GAP] is None)
        assert (r[SENT] > 0) == (r["viewers"] > r["private runs"])
    assert "| viewers |" in done.stdout
