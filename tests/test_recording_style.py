"""What a recording shows in Rerun's viewer (issue 12, G): series names without
combining marks, the dashboard's colours (truth thin, estimate thick), log₁₀ copies
of the norms and V, axes on the patch views, and a text log of settled, rounded
changes beside the exact ``events`` property."""

import unicodedata

import numpy as np
import pytest

from rollobs_app import scenario as sc
from rollobs_app.core.problem import Event
from rollobs_app.io import rrd as R
from rollobs_app.io.rrd.layout import log10_entity
from rollobs_app.io.rrd.reader import _Chunks, _stack_scalars
from rollobs_app.models import base as columns
from rollobs_app.models.vehicle import MODEL

pytestmark = pytest.mark.unit


def argb(rgb) -> int:
    """Rerun's packed RGBA (opaque) of an RGB triple."""
    r, g, b = rgb
    return (r << 24) | (g << 16) | (b << 8) | 0xFF


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """The paper's run for 2 s, with a Γ drag (11 changes 10 ms apart) at 0.5 s, then a
    θ1 change at 1.5 s."""
    s = sc.load(sc.resolve("paper_mu_split")).edits({"run.duration": 2.0})
    dt = s.numerics.dt
    drag = [
        Event(0.5 + 0.01 * i, round((0.5 + 0.01 * i) / dt), "observer.Gamma", [g, g])
        for i, g in enumerate(np.linspace(2e4, 3e4, 11) + 0.123456789)
    ]
    events = [*drag, Event(1.5, round(1.5 / dt), "friction.theta_1", 0.9000000000000001)]
    path = tmp_path_factory.mktemp("style") / "run.rrd"
    with R.RrdWriter(path, s) as w:
        for ev in events:
            w.event(ev)
        traj = sc.simulate_scenario(s, events=events, sinks=[w])
        w.close()
    return path, traj, events


def series_lines(chunks, entity):
    rb = chunks.static[entity][0]
    return {k: rb.column(f"SeriesLines:{k}").to_pylist()[0] for k in ("names", "colors", "widths")}


def test_names_have_no_combining_marks_and_take_the_dashboards_colours(recorded):
    chunks = _Chunks(recorded[0], None)
    names = [n for e in R.scalars(MODEL) for n in series_lines(chunks, e)["names"]]
    assert not [n for n in names if any(unicodedata.combining(ch) for ch in n)]  # θ̂ drew as θ
    theta = series_lines(chunks, "theta/front")
    assert theta["names"] == ["θ₁ true", "θ₁ estimate"]
    assert theta["colors"] == [argb(columns.FRONT)] * 2 and theta["widths"] == [columns.THIN, columns.THICK]
    assert series_lines(chunks, "theta/rear")["colors"] == [argb(columns.REAR)] * 2
    assert series_lines(chunks, "norms")["colors"][2] == argb(columns.PURPLE)  # ‖(X̃, z̃)‖, as the dashboard's
    assert series_lines(chunks, "norms_log10")["names"][2].startswith("log₁₀ ")


def test_norms_and_v_are_recorded_as_log10_too(recorded):
    path, traj, _ = recorded
    chunks = _Chunks(path, None)
    for entity, keys in (("norms", ("norm_true", "norm_hat", "norm_err")), ("pe/lyapunov_V", ("lyapunov_V",))):
        t, logs = _stack_scalars(chunks, log10_entity(entity), len(keys))
        idx = np.round(t * 1e-9 / 1e-3).astype(int)  # the run's samples at 1 kHz
        want = np.log10(np.maximum(np.stack([traj.data[k] for k in keys], axis=1)[idx], 1e-14))
        np.testing.assert_allclose(logs, want, rtol=0, atol=1e-12)
    assert {"norms_log10", "pe/lyapunov_V_log10"} <= set(chunks.temporal)
    assert set(R.read(path).data) == set(traj.data)  # the reader takes the series, not their logs


def test_the_patch_views_have_axes_in_mm(recorded):
    path, traj, _ = recorded
    chunks = _Chunks(path, None)
    L1, L2 = (1000 * x for x in traj.scenario.plant.L)
    for axle, L, y in (("front", L1, 10.0), ("rear", L2, 5.0)):
        labels = chunks.static[f"profiles/{axle}/axes/ticks"][0].column("Points2D:labels").to_pylist()[0]
        assert labels[0] == "0 mm" and labels[-3] == f"{L:g} mm" and labels[-2:] == [f"+{y:g} mm", f"−{y:g} mm"]


def test_the_text_log_has_one_rounded_line_per_settled_change_and_the_property_every_change(recorded):
    path, _, events = recorded
    chunks = _Chunks(path, None)
    texts = [x for rb in chunks.temporal["events"] for x in rb.column("TextLog:text").to_pylist()]
    texts = [x[0] if isinstance(x, list) else x for x in texts]
    assert texts == ["observer.Gamma = [30000.0, 30000.0] (changed over t = 0.50–0.60 s)", "friction.theta_1 = 0.9"]
    assert R.info(path).events == events  # exact, every one: a replay re-simulates them
