"""`rollobs bench`, section 3 (recording): the structure of its tables in a --quick
run. No timing assertions: performance is shown by the benchmark, not by timed tests."""

import json

import pytest

from rollobs_app.bench import recording as bench_recording
from rollobs_app.bench import registry
from rollobs_app.cli import main

COLUMNS = [
    "run",
    "recording",
    "wall [s]",
    "CPU [s]",
    "n",
    "spread [s]",
    "overhead [s]",
    "overhead [%]",
    "CPU overhead [%]",
    "limit [s]",
    "met",
]


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    """One `rollobs bench --quick --only recording --json` run, through the command line."""
    d = tmp_path_factory.mktemp("bench-rec")
    out = d / "bench.json"
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main(["bench", "--quick", "--only", "recording", "--json", str(out), "--cache-dir", str(d / "cache")])
    assert code == 0
    return dict(text=buf.getvalue(), json=json.loads(out.read_text()))


def tables(q):
    return {t["key"]: t for t in q["json"]["tables"]}


@pytest.mark.unit
def test_section_is_registered_in_order():
    sec = registry.SECTIONS["recording"]
    assert sec.order == 30 and sec.func is bench_recording.recording_rows


@pytest.mark.integration
def test_recording_table_pairs_plain_and_recorded_runs(quick):
    t = tables(quick)
    assert list(t) == ["recording", "recording_targets"]
    rec = t["recording"]
    assert rec["columns"] == COLUMNS
    rows = rec["rows"]
    assert [(r["run"].split("`")[1], r["recording"]) for r in rows] == [
        ("rollobs run", "without recording"),
        ("rollobs run", "with --rrd"),
        ("simulate_scenario", "without recording"),
        ("simulate_scenario", "with RrdWriter"),
    ]
    n_cli, n_proc = bench_recording.repeats(True)
    for plain, recorded, n in ((rows[0], rows[1], n_cli), (rows[2], rows[3], n_proc)):
        for r in (plain, recorded):
            assert r["n"] == n and r["timing"]["n"] == n and len(r["timing"]["cpu"]) == n
            assert r["timing"]["min"] <= r["wall [s]"] <= r["timing"]["max"] and r["CPU [s]"] > 0
        assert "overhead [s]" not in plain
        assert recorded["overhead [s]"] == pytest.approx(recorded["wall [s]"] - plain["wall [s]"])
        assert recorded["overhead [%]"] == pytest.approx(100 * recorded["overhead [s]"] / plain["wall [s]"])
        assert recorded["limit [s]"] == pytest.approx(max(0.25 * plain["wall [s]"], 0.5))
        assert recorded["met"] == ("yes" if recorded["overhead [s]"] <= recorded["limit [s]"] else "NO")
    assert "### 3. Recording (.rrd) on the paper run" in quick["text"]
    assert "3. Recording — not measured yet" not in quick["text"]


@pytest.mark.integration
def test_targets_state_the_file(quick):
    rows = tables(quick)["recording_targets"]["rows"]
    assert [r["figure"].split(",")[0] for r in rows] == [
        "recording overhead",
        ".rrd size",
        "`rerun rrd verify` on the file",
    ]
    size = rows[1]["measured"]
    mb = float(size.split(" MB")[0])
    assert 0.05 < mb < 5.0 and rows[1]["met"] == "yes"  # 0.2 s at 100 Hz: the head plus 21 frames
    assert "MB per simulated minute" in size
    assert rows[2]["measured"] == "passes" and rows[2]["met"] == "yes"
    assert rows[0]["met"] in ("yes", "NO") and "medians of 2" in rows[0]["measured"]
