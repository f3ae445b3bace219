"""`rollobs bench`: the structure of its tables (a --quick smoke run). No timing
assertions: performance is shown by the benchmark, not by timed unit tests."""

import json

import numpy as np
import pytest

from rollobs_app.bench import registry
from rollobs_app.bench import run as bench
from rollobs_app.bench.accuracy import VARIABLES_COLS
from rollobs_app.cli import main


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    """One `rollobs bench --quick --json` run, through the command line, of every section
    but recording and dashboard (tests/test_bench_recording.py and
    tests/test_bench_dashboard.py run those)."""
    d = tmp_path_factory.mktemp("bench")
    out = d / "bench.json"
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main(
            [
                "bench",
                "--quick",
                "--json",
                str(out),
                "--cache-dir",
                str(d / "cache"),
                *[a for s in ("accuracy", "batch", "cluster", "targets") for a in ("--only", s)],
            ]
        )
    assert code == 0
    return dict(text=buf.getvalue(), json=json.loads(out.read_text()), cache=d / "cache")


def tables(q):
    return {t["key"]: t for t in q["json"]["tables"]}


@pytest.mark.integration
def test_accuracy_table_has_both_schemes_and_the_paper_row(quick):
    acc = tables(quick)["accuracy"]
    for v in bench.VARIABLES:
        assert f"max {v}" in acc["columns"] and f"RMS {v}" in acc["columns"]
    for c in ("wall [s]", "n", "spread [s]", "real-time factor", "steps"):
        assert c in acc["columns"]
    schemes = [r["scheme"] for r in acc["rows"]]
    assert sum(s.startswith("default") for s in schemes) >= 2 and sum(s.startswith("paper") for s in schemes) >= 2
    paper = [r for r in acc["rows"] if "stands for Δt = 1e-6" in r["resolution"]]
    assert len(paper) == 1 and "Δξ=0.02, Δt=1e-05" in paper[0]["resolution"]
    for r in acc["rows"]:
        errs = [r[f"{k} {v}"] for k in ("max", "RMS") for v in bench.VARIABLES]
        assert all(np.isfinite(e) and e >= 0 for e in errs)
        assert all(r[f"RMS {v}"] <= r[f"max {v}"] for v in bench.VARIABLES)
        assert r["n"] >= 1 and r["wall [s]"] > 0
        assert r["real-time factor"] == pytest.approx(bench.QUICK_DURATION / r["wall [s]"])
        assert r["timing"]["n"] == r["n"] and r["timing"]["min"] <= r["wall [s]"] <= r["timing"]["max"]
        assert r["CPU [s]"] > 0 and len(r["timing"]["cpu"]) == r["n"]
    notes = " ".join(acc["notes"])
    assert "reference" in notes and "Richardson" in notes and "1e-6" in notes


@pytest.mark.integration
def test_default_scheme_is_more_accurate_than_upwind(quick):
    """Real behaviour, not timing: second order and exact transport beat first-order upwind."""
    rows = tables(quick)["accuracy"]["rows"]
    default = next(r for r in rows if "← default" in r["resolution"])
    paper = next(r for r in rows if "paper's setting" in r["resolution"])
    for v in ("v_y", "r"):  # (in 0.2 s θ̂ has barely left 0, so its errors are alike)
        assert paper[f"max {v}"] > 5 * default[f"max {v}"]


@pytest.mark.integration
def test_closing_ratios(quick):
    t = tables(quick)
    ratios = t["accuracy_ratios"]["rows"]
    assert [r["ratio"] for r in ratios] == [
        "max error, paper's setting / default",
        "RMS error, paper's setting / default",
        "wall time, paper's setting / default",
        "CPU time, paper's setting / default",
    ]
    acc = t["accuracy"]["rows"]
    default = next(r for r in acc if "← default" in r["resolution"])
    paper = next(r for r in acc if "paper's setting" in r["resolution"])
    assert ratios[0]["v_y"] == pytest.approx(paper["max v_y"] / default["max v_y"])
    assert ratios[2]["θ̂1"] == pytest.approx(paper["wall [s]"] / default["wall [s]"])
    assert set(t["reference"]["columns"]) == {"variable", "estimated max error", "observed order"}


@pytest.mark.integration
def test_batch_table(quick):
    b = tables(quick)["batch"]
    assert [(r["engine"], r["B"]) for r in b["rows"]] == [("numba", 1), ("numba", 8), ("NumPy", 1), ("NumPy", 8)]
    for r in b["rows"]:
        assert r["per run [s]"] == pytest.approx(r["wall [s]"] / r["B"])
    assert b["rows"][0]["wall / wall(B=1)"] == 1.0 and b["rows"][2]["wall / wall(B=1)"] == 1.0
    assert b["rows"][1]["NumPy over numba"] == pytest.approx(b["rows"][3]["wall [s]"] / b["rows"][1]["wall [s]"])
    m = tables(quick)["models"]  # one run of each model, side by side
    models = ["single_track", "lugre", "scalar"]
    assert [(r["model"], r["engine"]) for r in m["rows"]] == [(x, e) for e in ("numba", "NumPy") for x in models]
    for r in m["rows"]:
        assert r["CPU per step [µs]"] == pytest.approx(r["CPU [s]"] / r["steps"] * 1e6)
        vehicle = next(q for q in m["rows"] if q["engine"] == r["engine"])
        assert r["over the vehicle's"] == pytest.approx(r["CPU per step [µs]"] / vehicle["CPU per step [µs]"])


@pytest.mark.integration
def test_printed_report_and_hooks(quick):
    text = quick["text"]
    assert text.startswith("## rollobs bench — ")
    for title in ("### 1. Accuracy", "### 1b.", "### 2. Batched runs", "### 5.", "### Targets"):
        assert title in text
    assert "| scheme | engine | resolution |" in text
    assert "### 3. Recording" not in text and "### 4. Dashboard" not in text  # not asked for
    m = quick["json"]["machine"]
    assert m["cores"] >= 1 and m["date"].endswith("UTC")


@pytest.mark.integration
def test_targets_table_judges_the_quick_figures(quick):
    """The targets section on the figures of the sections before it: each row's verdict
    follows from its own measured value."""
    t = tables(quick)
    rows = {r["figure"]: r for r in t["targets"]["rows"]}
    assert list(rows) == [
        "paper run in process, default numerics, numba over NumPy",
        "paper run in process, wall per 10 s simulated",
        "sweep of B = 16 variations of the 0.2 s paper run",
        "accuracy of the defaults over the paper's setting, worst of v_y, r, θ̂1, θ̂2",
    ]
    sweep = rows["sweep of B = 16 variations of the 0.2 s paper run"]
    median = sweep["timing"]["median"]
    assert sweep["measured"].startswith(f"{median:.3g} s (n={sweep['timing']['n']}")
    assert sweep["met"] == ("yes" if median <= 3.0 else "NO")
    worst = min(t["accuracy_ratios"]["rows"][0][c] for c in VARIABLES_COLS)
    accuracy = rows["accuracy of the defaults over the paper's setting, worst of v_y, r, θ̂1, θ̂2"]
    assert accuracy["measured"] == f"{worst:.3g}×" and accuracy["met"] == ("yes" if worst >= 100 else "NO")
    assert t["targets"]["notes"] == ["--quick skips the command-line timings"]


@pytest.mark.integration
def test_reference_is_cached(quick, tmp_path):
    cached = list(quick["cache"].glob("reference-*.npz"))
    assert len(cached) == 1
    ctx = bench.Context(quick=True, cache_dir=quick["cache"], paper_scenario=bench_paper(), log=lambda s: None)
    ref, info = bench.reference(ctx, bench.paper_base(ctx))
    assert info["cached"] and ref["t"].shape == (round(bench.QUICK_DURATION * 1000) + 1,)


def bench_paper():
    from rollobs_app.scenario import SCENARIO_DIR

    return SCENARIO_DIR / "paper_mu_split.toml"


@pytest.mark.unit
def test_registered_sections_run_in_order(tmp_path, monkeypatch):
    monkeypatch.setattr(registry, "SECTIONS", dict(registry.SECTIONS))
    seen = []

    @bench.section("recording", order=30)
    def fake(ctx):
        seen.append(ctx.quick)
        _, tm = ctx.timed(lambda: None, repeats=3)
        return bench.Table(
            key="recording", title="3. Recording", columns=["what", "n"], rows=[{"what": "x", "n": tm.n}]
        )

    result = bench.run_bench(quick=True, cache_dir=tmp_path, only=["recording"], log=lambda s: None)
    assert seen == [True]
    assert [t.key for t in result["tables"]] == ["recording"]
    assert result["tables"][0].rows[0]["n"] == 3
    assert not any("3. Recording — not measured" in n for n in result["notes"])
    assert "### 3. Recording" in bench.report(result)


@pytest.mark.unit
def test_errors_and_repeat_policy():
    t = np.linspace(0, 1, 5)
    s = {"t": t, **{v: np.zeros(5) for v in bench.VARIABLES}}
    r = dict(s, v_y=np.array([0.0, 0.0, 3.0, 0.0, -4.0]))
    e = bench.errors(r, s)
    assert e["v_y"] == {"max": 4.0, "rms": pytest.approx(np.sqrt(25 / 5))} and e["r"]["max"] == 0.0
    with pytest.raises(ValueError, match="output grid"):
        bench.errors(dict(s, t=t + 0.1), s)
    assert [bench.repeats_for(x, False) for x in (1.0, 30.0, 100.0)] == [3, 2, 1]


@pytest.mark.integration
def test_cluster_table(quick):
    """Section 5: the same sweep in one process and on a LocalCluster; the same rows."""
    c = tables(quick)["cluster"]
    assert [r["same rows"] for r in c["rows"]] == ["—", "yes"]
    assert c["rows"][0]["speed-up"] == 1.0 and c["rows"][1]["wall [s]"] > 0
    assert "Per-task overhead" in " ".join(c["notes"])


@pytest.mark.unit
def test_startup_rows_judge_the_targets_and_feed_the_targets_table(monkeypatch, tmp_path):
    """The startup section's rows (issue 21, D) from its measurements, without taking
    them (each is minutes of a cold compile): the targets met or not, the serve rows'
    words, and the cold compile row the targets section then reads."""
    from rollobs_app.bench import startup, targets
    from rollobs_app.bench.registry import Timing

    monkeypatch.setattr("rollobs_app.bench.browser.unavailable", lambda: None)
    measured = dict(run_wall=31.0, run_cpu=30.0, announced=True, run_load=1.0)
    measured |= dict(batch_wall=1.3, batch_cpu=1.0, batch_load=1.0)
    monkeypatch.setattr(startup, "cold", lambda ctx: measured)
    monkeypatch.setattr(startup, "cli_run_wall", lambda ctx: Timing([0.9, 1.1, 1.0], [0.9, 1.0, 1.0]))
    seconds = {False: 44.0, True: 90.0}
    said = dict(page_said=True, terminal_said=True, simulated=5.0, load=1.0)
    monkeypatch.setattr(startup, "serve_takeover", lambda ctx, busy: dict(said, seconds=seconds[busy], busy=busy))
    ctx = bench.Context(quick=False, cache_dir=tmp_path, paper_scenario=bench_paper(), log=lambda s: None)
    t = startup.startup(ctx)
    met = [r["met"].split(" ")[0] for r in t.rows]
    assert met == ["NO", "yes", "yes", "yes", "yes"]  # 31 s > 30 s; 1.3 s; 1.0 s; 44 s ≤ 45 s; said
    assert "page said, terminal said" in t.rows[3]["met"]
    ctx.results["startup"] = [t]
    monkeypatch.setattr(targets, "cli_run_wall", lambda ctx, rrd=False: Timing([1.0], [1.0]))
    monkeypatch.setattr(targets, "sweep_batch", lambda ctx: Timing([2.0], [2.0]))
    monkeypatch.setattr(targets, "cold_compile", lambda ctx: pytest.fail("measured again"))
    rows = {r["figure"]: r for r in targets.targets(ctx).rows}
    first = rows["first compilation, cold cache (`rollobs run paper_mu_split`, whole command)"]
    assert first["measured"] == "31 s, announced" and first["met"].startswith("NO")
