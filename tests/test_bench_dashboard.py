"""The dashboard rows of `rollobs bench`: the section runs in --quick mode in headless
Chromium and its tables hold what they say. No timing targets asserted: performance
is shown by the benchmark, not by timed unit tests."""

import statistics

import pytest

from rollobs_app.bench import browser
from rollobs_app.bench import run as bench

pytestmark = pytest.mark.browser


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    reason = browser.unavailable()
    if reason:
        pytest.skip(reason)
    return bench.run_bench(
        quick=True, cache_dir=tmp_path_factory.mktemp("cache"), only=["dashboard"], log=lambda s: None
    )


def test_quick_dashboard_section(result):
    tables = {t.key: t for t in result["tables"]}
    assert list(tables) == ["dashboard", "dashboard_latency", "dashboard_map", "dashboard_targets"]
    (row,) = tables["dashboard"].rows
    assert row["browsers"] == 1 and row["asked"] == "1×" and row["windows"] == len(row["rtf"]) == 2
    assert row["real-time factor"] == statistics.median(row["rtf"])
    # a real-time factor, measured: no bound above, since a run paced at 1× that fell behind
    # on a loaded machine catches up, and a window of the catching up reads above 1
    assert row["real-time factor"] > 0
    assert row["plot frames/s (slowest browser)"] > 0  # the browser's plot received frames
    assert row["server CPU [cores]"] > 0 and row["browsers CPU [cores]"] > 0
    (lat,) = tables["dashboard_latency"].rows
    assert lat["changes"] == len(lat["ms"]) == 2 and all(0 < ms < 10_000 for ms in lat["ms"])
    assert lat["median [ms]"] == statistics.median(lat["ms"])
    alone, mp = tables["dashboard_map"].rows  # quick: 4 × 4 runs of 2 s, alone, then beside the live run
    assert alone["beside"] == "nothing" and alone["engine"] == "numba" and alone["wall [s]"] > 0
    assert mp["map"] == "4 × 4, runs of 2 s" and mp["wall [s]"] > 0 and mp["windows"] == len(mp["rtf"])
    assert mp["beside"] == "the live run at 1×, 1 browser"
    figures = [r["figure"] for r in tables["dashboard_targets"].rows]
    assert figures == ["real-time factor, recording on, 1 browser(s)", "slider → plot latency, 1 browser(s)"]
    notes = " ".join(tables["dashboard"].notes)
    assert "same" in notes and "cores" in notes and "recording" in notes


def test_the_report_prints_the_dashboard_tables(result):
    text = bench.report(result)
    assert "### 4. Dashboard in headless Chromium" in text and "### 4b. Dashboard" in text
    assert "4. Dashboard — not measured yet" not in text


def test_quick_log_section(tmp_path):
    """`rollobs bench --only log --quick`: a 30 s log in the dashboard with one browser;
    its table holds an edit latency per edit, the longest time between frames, and the
    target row compares the larger with 200 ms."""
    if browser.unavailable():
        pytest.skip(browser.unavailable())
    result = bench.run_bench(quick=True, cache_dir=tmp_path, only=["log"], log=lambda s: None)
    tables = {t.key: t for t in result["tables"]}
    assert list(tables) == ["log_source", "log_targets"]
    rows = {r["figure"]: r["value"] for r in tables["log_source"].rows}
    assert rows["the log"] == "0.5 min at 1 kHz (30001 rows)"
    assert rows["slider edit → its frame on the page (3 edits)"].startswith("median ")
    (target,) = tables["log_targets"].rows
    assert target["target"] == "≤ 200 ms" and target["met"] in ("yes", "NO")
    longest = float(rows["longest time between two frames while playing and editing"].split()[0])
    assert float(target["measured"].split()[0]) >= longest > 0
