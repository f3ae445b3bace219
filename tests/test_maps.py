"""The tuning map (sweep.maps), its worker processes (sweep.process) and its SVG
(dashboard.tuning), without a browser."""

from __future__ import annotations

import csv
import math
import multiprocessing
import threading
import time

import helpers
import numpy as np
import pytest

from rollobs_app import scenario as sc
from rollobs_app.cli import main
from rollobs_app.dashboard.tuning import colour, heatmap_svg
from rollobs_app.errors import ScenarioError
from rollobs_app.sweep import maps
from rollobs_app.sweep.maps import TuningMap
from rollobs_app.sweep.plan import Vary, parse_vary
from rollobs_app.sweep.process import Cancelled, ProcessExecutor
from rollobs_app.sweep.rows import sweep_csv_bytes


@pytest.fixture(scope="module")
def one_second():
    """The paper's run for 1 s on a 1 ms grid."""
    return helpers.short(1.0, base="paper_mu_split", fine=True)


@pytest.mark.unit
def test_grid_values_are_rounded_as_typed():
    assert parse_vary("observer.psi=5:500:log:3").values == (5.0, 50.0, 500.0)
    assert np.geomspace(5, 500, 3)[1] != 50.0  # what the rounding is for
    assert parse_vary("observer.rho=0:1:lin:4").values == (0.0, 0.333333333333, 0.666666666667, 1.0)


@pytest.mark.unit
def test_axis_refuses_a_bad_range_naming_the_key(one_second):
    for lo, hi, n, log, said in (
        (2.0, 1.0, 4, True, "from < to"),
        (0.0, 1.0, 4, True, "log range needs from > 0"),
        (1.0, 2.0, 1, False, "2 to 64 points"),
        (1.0, math.inf, 4, False, "from < to"),
    ):
        with pytest.raises(ScenarioError, match=said) as e:
            maps.axis(one_second, "observer.Gamma", lo, hi, n, log)
        assert str(e.value).startswith("Γ (every patch)")
    with pytest.raises(ScenarioError, match="Gamma"):  # a value the scenario refuses, before anything runs
        maps.axis(one_second, "observer.Gamma", 1.0, 1e13, 3, True)


@pytest.mark.integration
def test_the_map_in_a_worker_process_is_the_sweep_of_its_grid(one_second, tmp_path, capsys):
    """The map's export equals `rollobs sweep`'s table for the same grid (y outer,
    x fastest), to 1e-12; its values are the figure of merit of those rows."""
    x = maps.axis(one_second, "observer.Gamma", 1e3, 1e5, 3, True)
    y = maps.axis(one_second, "observer.psi", 5.0, 500.0, 2, True)
    ex = ProcessExecutor()
    seen = []
    m = maps.compute_map(one_second, x, y, "theta_hat_relerr_final", executor=ex, progress=seen.append)
    assert seen[-1] == 1.0 and len(seen) == 2  # one task per grid row
    assert multiprocessing.active_children() == []  # the workers are gone
    assert m.values.shape == (2, 3)
    src = tmp_path / "one_second.toml"
    src.write_text(one_second.dumps())
    out = tmp_path / "sweep.csv"
    assert (
        main(
            [
                "sweep",
                str(src),
                "--vary",
                "observer.psi=5:500:log:2",
                "--vary",
                "observer.Gamma=1e3:1e5:log:3",
                "--export",
                str(out),
                "--quiet",
            ]
        )
        == 0
    )
    capsys.readouterr()
    ours = list(csv.reader(sweep_csv_bytes(m.rows, m.keys).decode().splitlines()))
    theirs = list(csv.reader(out.read_text().splitlines()))
    assert ours[0] == theirs[0] and len(ours) == len(theirs) == 7
    for a, b in zip(ours[1:], theirs[1:]):
        for u, v in zip(a, b):
            assert u == v or math.isclose(float(u), float(v), rel_tol=1e-12, abs_tol=1e-300)
    col = theirs[0].index("theta_hat_relerr_final")
    np.testing.assert_allclose(m.values.ravel(), [float(r[col]) for r in theirs[1:]], rtol=1e-9)
    assert m.best() == tuple(int(k) for k in np.unravel_index(np.argmin(m.values), m.values.shape)[::-1])


@pytest.mark.unit
def test_convergence_time_is_the_last_phases_counted_from_its_change():
    rows = [
        {"status": "finished", "t_conv_since_change_1": 1.0, "t_conv_since_change_2": 0.7},
        {"status": "finished", "t_conv_since_change_1": 1.0, "t_conv_since_change_2": math.nan},
        {"status": "diverged", "t_conv_since_change_1": 1.0, "t_conv_since_change_2": 0.2},
        {"status": "finished", "t_conv_since_change_1": 0.4},  # one phase: from t = 0
    ]
    v = maps.metric_values(rows, "t_conv")
    assert v[0] == 0.7 and math.isnan(v[1]) and math.isnan(v[2]) and v[3] == 0.4


@pytest.mark.integration
def test_cancel_ends_the_workers_and_a_broken_task_is_said(one_second):
    x = maps.axis(one_second, "observer.Gamma", 1e3, 1e5, 4, True)
    y = maps.axis(one_second, "observer.psi", 5.0, 500.0, 8, True)
    ex = ProcessExecutor()
    threading.Timer(1.0, ex.cancel).start()
    t0 = time.perf_counter()
    with pytest.raises(Cancelled):
        maps.compute_map(one_second.edits({"run.duration": 30.0}), x, y, "rms_norm_err", executor=ex)
    assert time.perf_counter() - t0 < 5.0 and multiprocessing.active_children() == []
    with pytest.raises(RuntimeError, match="ScenarioError") as e:
        ex.run([("[observer]\nq = -1\n", ["observer.q"], [(1.0,)], 0.02)], lambda i, rows: None)
    assert "\n" not in str(e.value)


@pytest.mark.integration
def test_a_cancel_just_before_the_run_starts_is_not_lost(one_second):
    """A map cancelled before its executor's run begins (its page closed at once) stops
    with ``Cancelled`` instead of running to its end."""
    x = maps.axis(one_second, "observer.Gamma", 1e3, 1e5, 4, True)
    y = maps.axis(one_second, "observer.psi", 5.0, 500.0, 8, True)
    ex = ProcessExecutor()
    ex.cancel()
    with pytest.raises(Cancelled):
        maps.compute_map(one_second.edits({"run.duration": 30.0}), x, y, "rms_norm_err", executor=ex)
    assert multiprocessing.active_children() == []


def _map(values, metric="rms_norm_err") -> TuningMap:
    values = np.asarray(values, float)
    ny, nx = values.shape
    return TuningMap(
        Vary("observer.Gamma", tuple(np.geomspace(1e3, 1e5, nx))),
        Vary("observer.psi", tuple(np.geomspace(5, 500, ny))),
        metric,
        [],
        values,
    )


@pytest.mark.unit
def test_the_heatmap_shows_every_cell_the_gaps_the_choice_and_the_setting():
    m = _map([[1e-3, 1e-2, math.nan], [1e-4, 1e-1, 1.0]])
    svg = heatmap_svg(m, selected=(2, 1), mark=(1e4, 50.0))
    assert svg.count("data-cell=") == 6 and svg.count('fill="url(#rollobs-hatch)"') == 2  # one cell, one legend
    assert 'data-selected="2,1"' in svg and 'data-mark="1"' in svg
    assert f'fill="{colour(0.0)}" data-cell="0,1"' in svg  # the smallest, 1e-4, darkest
    assert f'fill="{colour(1.0)}" data-cell="2,1"' in svg  # the largest, 1.0, brightest
    assert "0.0001" in svg and ">1<" in svg  # the colour bar in the metric's values (log scale)
    assert "Γ (every patch) = 1e5, ψ [1/s] = 5: no value" in svg
    assert "data-mark" not in heatmap_svg(m, mark=(1e6, 50.0))  # outside the map: no ring
    assert colour(0.0) == "#440154" and colour(1.0) == "#fde725" and colour(2.0) == colour(1.0)


@pytest.mark.integration
@pytest.mark.slow
def test_a_worker_that_compiles_says_so(one_second, tmp_path, monkeypatch):
    """On an empty numba cache the worker compiles (about a minute) and its note
    reaches the parent, which the Map tab shows."""
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "numba"))  # the spawned worker's cache: empty
    notes = []
    ex = ProcessExecutor(report=notes.append)
    x = maps.axis(one_second, "observer.Gamma", 1e3, 1e5, 2, True)
    y = maps.axis(one_second, "observer.psi", 5.0, 500.0, 2, True)
    maps.compute_map(one_second, x, y, "rms_norm_err", executor=ex)
    assert notes and notes[0] == "compiling (first run only)…"


@pytest.mark.unit
def test_a_map_over_noise_seeds_is_the_mean_of_the_sweep_over_them(one_second, tmp_path, capsys):
    """The noise-seed figure of merit: K = 3 runs per cell (run.seed from the scenario's
    on, fastest in the rows); each cell is the mean of its runs' RMS ‖θ̂ − θ‖ over the
    last second; the export is `rollobs sweep … --vary run.seed=…`'s table to 1e-12;
    different seeds do give different noise."""
    noisy = one_second.edits({"sensors.noise_Y1": [0.02, 0.02], "sensors.noise_Y2": [10.0, 10.0], "run.seed": 5})
    x = maps.axis(noisy, "observer.Gamma", 1e3, 1e4, 2, True)
    y = maps.axis(noisy, "observer.psi", 5.0, 50.0, 2, True)
    m = maps.compute_map(noisy, x, y, "rms_theta_hat_err_last_1s", seeds=3)
    assert m.keys == ["observer.psi", "observer.Gamma", "run.seed"] and m.seeds.values == (5.0, 6.0, 7.0)
    per_run = np.array([r["rms_theta_hat_err_last_1s"] for r in m.rows]).reshape(2, 2, 3)
    np.testing.assert_array_equal(m.values, per_run.mean(axis=2))
    assert np.all(np.ptp(per_run, axis=2) > 0)  # the seeds differ
    src = tmp_path / "noisy.toml"
    src.write_text(noisy.dumps())
    out = tmp_path / "sweep.csv"
    assert (
        main(
            [
                "sweep",
                str(src),
                "--vary",
                "observer.psi=5:50:log:2",
                "--vary",
                "observer.Gamma=1e3:1e4:log:2",
                "--vary",
                "run.seed=5:7:lin:3",
                "--export",
                str(out),
                "--quiet",
            ]
        )
        == 0
    )
    capsys.readouterr()
    ours = list(csv.reader(sweep_csv_bytes(m.rows, m.keys).decode().splitlines()))
    theirs = list(csv.reader(out.read_text().splitlines()))
    assert ours[0] == theirs[0] and len(ours) == len(theirs) == 13
    for a, b in zip(ours[1:], theirs[1:]):
        for u, v in zip(a, b):
            assert u == v or math.isclose(float(u), float(v), rel_tol=1e-12, abs_tol=1e-300)
    with pytest.raises(ScenarioError, match="noise seeds: 2 to 32"):
        maps.seed_axis(noisy, 1)


@pytest.mark.unit
def test_a_map_offers_the_error_of_each_parameter_the_model_names():
    from rollobs_app.scenario.runs import varied_key
    from rollobs_app.sweep.maps import current, map_keys

    for name, keys in (("paper_mu_split", ("sigma", "m")), ("lugre_traction", ("sigma0", "Fn"))):
        base = sc.load(sc.resolve(name))
        offered = map_keys(base)
        for k in keys:
            key = f"observer.model_error.{k}"
            assert key in offered and current(base, key) == 0.0
            # what a cell applies: the observer's own value, the plant's × 1.1
            new = sc.apply_variation(base, {key: 0.1})
            assert current(new, key) == pytest.approx(0.1) and varied_key(key) == f"observer.model.{k}"


@pytest.mark.unit
def test_map_axes_are_rounded_to_what_their_labels_say_and_the_best_cell_stays_outlined():
    from rollobs_app.sweep.maps import rounded

    assert rounded((1.0, 11.5506485004, 133.352143216)) == (1.0, 11.6, 133.0)
    assert rounded((1.0, 1.0004, 1.0008)) == (1.0, 1.0004, 1.0008)  # more digits where 3 would merge them
    m = TuningMap(
        x=Vary("observer.psi", (1.0, 2.0)),
        y=Vary("observer.Gamma", (10.0, 20.0)),
        metric="rms_norm_err",
        values=np.array([[1.0, 2.0], [3.0, 4.0]]),
        rows=[],
    )
    svg = heatmap_svg(m, selected=(1, 1))
    assert 'data-best="0,0"' in svg and 'data-selected="1,1"' in svg
    assert "data-best" not in heatmap_svg(m, selected=(0, 0))  # the best chosen: one outline
