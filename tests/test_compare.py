"""The comparison table (dashboard/compare.py): its rows are ``rollobs sweep``'s figures
for each observer's gains, and the pin's are the same figures of what it kept."""

from __future__ import annotations

import math

import pytest

from rollobs_app import scenario as sc
from rollobs_app.dashboard import compare
from rollobs_app.dashboard.live import LiveRun
from rollobs_app.dashboard.plots import pin_of
from rollobs_app.sweep.plan import Vary
from rollobs_app.sweep.run import sweep

pytestmark = pytest.mark.integration  # whole runs, compiled where the engine is ready


@pytest.fixture(scope="module")
def paper():
    base = sc.load(sc.resolve("paper_mu_split"))  # 10 s: phase 2 converges at t = 9.6 s
    return base.edit("observer.variant", [{"name": "Γ ×10", "Gamma": [5e4, 5e4]}])


def test_each_observer_row_is_the_sweeps_row_for_its_gains(paper):
    rows = compare.observer_rows(paper)
    assert [r[compare.KEY] for r in rows] == ["main", "Γ ×10"]
    swept = sweep(paper.main, [Vary("observer.Gamma", (paper.main.observer.Gamma[0], 5e4))])
    for mine, theirs in zip(rows, swept):
        figures = [k for k in theirs if k not in ("observer.Gamma", "status")]
        assert len(figures) >= 8 and mine["status"] == theirs["status"] == "finished"
        for k in figures:
            a, b = mine[k], theirs[k]
            assert (math.isnan(a) and math.isnan(b)) or a == pytest.approx(b, rel=1e-9, abs=1e-12), k
    assert rows[1]["t_conv_since_change_2"] < rows[0]["t_conv_since_change_2"]  # Γ ×10 is faster


def test_the_pins_row_measures_what_the_pin_kept(paper):
    main = paper.main
    with LiveRun(main, running=False) as run:
        run.step_once(round(main.run.duration / main.numerics.dt))
        rows, t_change, start, edits = run.request(LiveRun.pin_rows)
        pin = pin_of(rows, t_change, start, edits, run.snapshot())
    row = compare.pin_row(pin)
    assert row[compare.KEY] == compare.PINNED and math.isnan(row["rms_state_err"])
    full = compare.observer_rows(main)[0]
    # the same run: the convergence times agree to the pin's coarse samples (20 a second)
    for k in ("t_conv_since_change_1", "t_conv_since_change_2"):
        assert row[k] == pytest.approx(full[k], abs=0.05 + 1e-9), k
    assert row["theta_hat_relerr_final"] == pytest.approx(full["theta_hat_relerr_final"], rel=1e-6)
    table = compare.table([full, row])
    text = compare.markdown(table, {})
    assert text.count("\n") == 3 and "**pinned**" in text and "phase 2" in text
    assert compare.csv_bytes(table).decode().splitlines()[0].startswith("observer,status,t_conv_since_change_1")
