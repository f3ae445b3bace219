"""The time step the dashboard picks when its Discretisation controls switch the
scheme (dashboard/numerics.py): no browser. A scenario's own dt comes back with its
own scheme; upwind takes the largest dt_own / k that the core's CFL check accepts."""

from __future__ import annotations

from types import SimpleNamespace

import pytest
from helpers import wait_for

from rollobs_app import scenario as sc
from rollobs_app.core.problem import upwind_cfl
from rollobs_app.dashboard import numerics
from rollobs_app.scenario.schema import Numerics


@pytest.fixture(scope="module")
def fine():
    """The paper's scenario with its own dt = 0.25 ms (characteristics)."""
    s = sc.load(sc.resolve("paper_mu_split")).edit("numerics.dt", 2.5e-4)
    assert s.numerics.scheme == "characteristics" and s.numerics.dt == 2.5e-4
    return s


def switch(scenario, own, scheme, segments=16, dxi=0.02):
    """What the dashboard's callback does: the scenario after switching to ``scheme``."""
    new = numerics.switched(
        scheme, scenario.numerics, own.numerics, segments=segments, dxi=dxi, Lambda_max=numerics.lambda_max(scenario)
    )
    return scenario.edit("numerics", new)  # the core's checks (CFL, output grid) run here


@pytest.mark.unit
def test_switching_to_upwind_and_back_keeps_the_scenarios_own_dt(fine):
    up = switch(fine, fine, "upwind")
    assert up.numerics.scheme == "upwind" and up.numerics.dxi == 0.02
    assert up.numerics.dt < 2.5e-4
    back = switch(up, fine, "characteristics")
    assert back.numerics.scheme == "characteristics"
    assert back.numerics.dt == 2.5e-4  # was forced to the default
    assert back.numerics == fine.numerics


@pytest.mark.unit
def test_characteristics_dt_is_the_default_for_a_scenario_of_the_other_scheme():
    assert numerics.characteristics_dt(Numerics(scheme="characteristics", dt=2e-3)) == 2e-3
    assert numerics.characteristics_dt(Numerics(scheme="upwind", dt=1e-4)) == Numerics().dt == 5e-4


@pytest.mark.unit
@pytest.mark.parametrize("dt_own", [1e-3, 5e-4, 2e-3, 2.5e-4])
@pytest.mark.parametrize("lam", [1.0, 181.8, 222.2222222222222, 333.3, 2000.0, 20.0 / 0.11])
@pytest.mark.parametrize("dxi", [0.05, 0.02, 0.01])
def test_upwind_dt_is_the_largest_divisor_of_dt_own_within_the_cfl_limit(dt_own, lam, dxi):
    dt = numerics.upwind_dt(dt_own, lam, dxi)
    k = round(dt_own / dt)
    assert k >= 1 and dt == dt_own / k  # on the scenario's own time grid
    assert upwind_cfl(lam, dt, dxi) <= 1.0
    assert k == 1 or upwind_cfl(lam, dt_own / (k - 1), dxi) > 1.0  # the largest such dt


@pytest.mark.unit
@pytest.mark.parametrize("dxi", [0.05, 0.02, 0.01])
def test_upwind_dt_is_accepted_by_the_core_and_keeps_the_output_grid(fine, dxi):
    up = switch(fine, fine, "upwind", dxi=dxi)
    lam = numerics.lambda_max(fine)
    assert up.numerics.dt == numerics.upwind_dt(2.5e-4, lam, dxi)
    assert upwind_cfl(lam, up.numerics.dt, dxi) <= 1.0
    assert up.output_every * up.numerics.dt == pytest.approx(1.0 / up.run.output_rate)
    assert up.numerics.segments_per_step == fine.numerics.segments_per_step  # the other scheme's kept


@pytest.mark.integration
def test_the_dashboard_switches_to_upwind_and_back_to_the_scenarios_own_dt(fine, tmp_path):
    """The Scheme dropdown's callback, as a browser change calls it (no browser needed)."""
    from rollobs_app.bench.browser import free_port
    from rollobs_app.dashboard.app import Dashboard

    d = Dashboard(fine, port=free_port(), running=False, record_dir=tmp_path).start()
    browser_change = SimpleNamespace(client=object())
    try:

        def choose(scheme: str) -> Numerics:
            d.scheme.value = scheme  # (a change from Python calls back with client None)
            d._on_numerics(browser_change)
            assert wait_for(lambda: d.live.latest.scenario.numerics.scheme == scheme)
            return d.live.latest.scenario.numerics

        up = choose("upwind")
        assert up.scheme == "upwind" and up.dt == numerics.upwind_dt(2.5e-4, numerics.lambda_max(fine), up.dxi)
        back = choose("characteristics")
        assert back.scheme == "characteristics" and back.dt == 2.5e-4
        assert d.live.rejections == 0
    finally:
        d.stop()
