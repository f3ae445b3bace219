"""An observer whose model is not the plant's (issue 22, C): ``[observer.model]`` over the
model's table for the observer alone, in variants and sweeps (docs/model-error.md)."""

import dataclasses

import numpy as np
import pytest

from rollobs_app import scenario as sc
from rollobs_app.core.measured import Measured
from rollobs_app.core.metrics import phase_bias
from rollobs_app.core.outputs import Trajectory
from rollobs_app.core.problem import Event
from rollobs_app.core.simulation import Simulation
from rollobs_app.scenario.runs import varied_key
from rollobs_app.sweep import maps, parse_vary, sweep

pytestmark = pytest.mark.unit

# the observer's side of a run: what an observer error changes
ESTIMATES = ("X_hat", "theta_hat", "K1z_hat", "z_hat", "norm_hat")
# the plant's side and the measurements: what it may not
TRUTH = ("X", "theta", "K1z", "z", "U", "Y1", "Y2")


def numpy(s):
    return s.edit("numerics.engine", "numpy")


@pytest.fixture(scope="module")
def paper():
    return numpy(sc.load(sc.resolve("paper_mu_split")).edit("run.duration", 1.0))


@pytest.fixture(scope="module")
def wheel():
    return numpy(sc.load(sc.resolve("lugre_traction")).edit("run.duration", 1.0))


@pytest.fixture(scope="module")
def paper_run(paper):
    return sc.simulate_scenario(paper)


def same(a, b, keys):
    for k in keys:
        assert np.array_equal(a.data[k], b.data[k]), k


@pytest.mark.parametrize("name", ["paper", "wheel"])
def test_the_exact_model_as_an_override_is_the_run_without_one(name, request):
    base = request.getfixturevalue(name)
    key = {"paper": "sigma", "wheel": "sigma0"}[name]
    exact = base.edit(f"observer.model.{key}", base.value(f"{base.section}.{key}"))
    assert exact.observer.model is not None and exact.observed == base.plant
    same(sc.simulate_scenario(exact), sc.simulate_scenario(base), ESTIMATES + TRUTH)
    # and the observer's own System, equal to the plant's, steps as the plant's does
    problem = base.problem()
    forced = dataclasses.replace(problem, observer_system=base.model.model.system([base.plant]))
    assert forced.not_compiled()
    a, b = Simulation(problem), Simulation(forced)
    a.step(400), b.step(400)
    for k, v in a.sample().items():
        assert np.array_equal(v, b.sample()[k]), k


def test_an_override_leaves_the_plant_and_its_measurements_alone(paper, paper_run):
    wrong = paper.edits({"observer.model.m": 1560.0, "observer.model.sigma": [198.0, 415.0]})
    assert wrong.observed.m == 1560.0 and wrong.plant == paper.plant
    tr = sc.simulate_scenario(wrong)
    same(tr, paper_run, TRUTH)
    assert not np.array_equal(tr.theta_hat, paper_run.theta_hat)
    assert not np.array_equal(tr.X_hat, paper_run.X_hat)


def test_only_what_enters_sigma_biases_theta_hat(paper, paper_run):
    """The estimator reads Y1, Y2 and the observer's Σ and h2⁻¹ alone: a wrong mass,
    inertia or patch length leaves θ̂ as it was, to the bit, and changes the states."""
    tr = sc.simulate_scenario(paper.edits({"observer.model.m": 1430.0, "observer.model.L": [0.12, 0.1]}))
    assert np.array_equal(tr.theta_hat, paper_run.theta_hat)
    assert np.max(np.abs(tr.X_hat - paper_run.X_hat)) > 1e-3


def test_a_stiffness_error_scales_theta_hat_by_its_inverse():
    """Σ = −s|v|/μ enters Y2 only as θΣ: an observer with ŝ = (1 + e)s fits θ/(1 + e)."""
    base = numpy(sc.load(sc.resolve("scalar_contact")).edits({"run.duration": 4.0, "friction.theta_1": [[0.0, 1.5]]}))
    for e in (-0.2, 0.2):
        tr = sc.simulate_scenario(base.edit("observer.model.s", 50.0 * (1 + e)))
        assert tr.theta_hat[-1, 0] / 1.5 == pytest.approx(1 / (1 + e), rel=2e-3)


def test_a_variant_with_model_error_is_the_main_observer_with_it(paper):
    error = {"sigma": [198.0, 415.0], "mu": {"value": [0.9, 1.0]}}
    with_variant = paper.edit("observer.variant", [{"name": "stiffness +20 %", "model": error}])
    assert sc.loads(with_variant.dumps()) == with_variant
    tr = sc.simulate_scenario(with_variant)
    ((variant, vs),) = with_variant.variants()
    alone = sc.simulate_scenario(paper.edit("observer.model", error))
    assert vs.observed == alone.scenario.observed
    for k in ESTIMATES:  # to 1e-12 of each series' size
        size = np.max(np.abs(alone.data[k]))
        np.testing.assert_allclose(tr.variants[variant.name].data[k], alone.data[k], rtol=0, atol=1e-12 * size)
    same(tr, sc.simulate_scenario(paper), ESTIMATES)  # the main observer is the exact model's


def test_a_variant_s_model_goes_over_the_main_observer_s(paper):
    s = paper.edits({"observer.model.m": 1400.0, "observer.variant": [{"name": "v", "model": {"Iz": 2100.0}}]})
    ((_, vs),) = s.variants()
    assert (vs.observed.m, vs.observed.Iz, s.observed.Iz) == (1400.0, 2100.0, 2000.0)


@pytest.mark.parametrize(
    "text, said",
    [
        ("[observer.model]\nsigmaa = [1.0, 1.0]\n", "observer.model.sigmaa: unknown key (did you mean 'sigma'?"),
        ("[observer.model]\nm = -1.0\n", "observer.model.m: must be > 0, got -1.0"),
        ("[observer.model]\nm = 'heavy'\n", "observer.model.m: expected a number, got 'heavy'"),
        ("[observer.model]\nsigma = [1.0]\n", "observer.model.sigma: expected 2 values, got 1"),
        ("[observer.model.mu]\nvalue = [0.0, 1.0]\n", "observer.model.mu.value: must be > 0"),
        ("[observer.model.mu]\nkind = 'dahl'\n", "observer.model.mu.kind: must be one of 'constant', 'stribeck'"),
        ("[[observer.variant]]\nname = 'a'\nmodel = {Iz = -2.0}\n", "observer.variant[0].model.Iz: must be > 0"),
        ("[model]\nname = 'lugre'\n[observer.model]\nsigma = 1.0\n", "observer.model.sigma: unknown key (did you mean"),
    ],
)
def test_bad_overrides_are_refused_in_one_line(text, said):
    with pytest.raises(sc.ScenarioError) as e:
        sc.loads(text, source="my.toml")
    assert str(e.value).startswith(f"my.toml: {said}") and "\n" not in str(e.value)


def test_edits_and_timed_events_reach_the_observer_s_model(paper, paper_run):
    with pytest.raises(sc.ScenarioError, match=r"^observer.model.sigmx: unknown key \(did you mean 'sigma'\?"):
        paper.edit("observer.model.sigmx", 1.0)
    assert paper.edit("observer.model.mu.kind", "stribeck").observed.mu.kind == "stribeck"
    cleared = paper.edit("observer.model.m", 1400.0).edit("observer.model", {})  # an empty table: no error
    assert cleared.observed == paper.plant and cleared.problem().observer_system is None
    tr = sc.simulate_scenario(paper, events=[Event(0.5, 1000, "observer.model.sigma", [198.0, 415.0])])
    before, after = tr.t <= 0.5, tr.t > 0.5
    assert np.array_equal(tr.theta_hat[before], paper_run.theta_hat[before])
    assert not np.allclose(tr.theta_hat[after], paper_run.theta_hat[after])


def test_the_compiled_engine_says_why_not_and_auto_runs_numpy(paper):
    wrong = paper.edits({"numerics.engine": "auto", "observer.model.sigma": [198.0, 415.0]})
    assert Simulation(wrong.problem()).engine == "numpy"
    with pytest.raises(sc.ScenarioError, match=r"'numba' cannot run this problem: its observer runs a model of its"):
        wrong.edit("numerics.engine", "numba")
    with pytest.raises(sc.ScenarioError, match=r"numerics.engine: .numba. cannot run this problem: observer.variant"):
        paper.edits({"numerics.engine": "numba", "observer.variant": [{"name": "v", "model": {"m": 1400.0}}]})
    assert sc.observers(paper.edit("observer.variant", [{"name": "v", "model": {"m": 1400.0}}])).not_compiled()
    exact = paper.edits({"numerics.engine": "auto", "observer.model.sigma": [165.0, 415.0]})
    assert exact.problem().observer_system is None and exact.problem().not_compiled() is None


def test_a_sweep_key_sets_the_observer_s_model_as_a_scenario_does(paper):
    varies = [parse_vary("observer.model_error.sigma[0]=-0.2:0.2:lin:2")]
    rows = sweep(paper, varies)
    for row, e in zip(rows, (-0.2, 0.2)):
        alone = paper.edit("observer.model.sigma", [165.0 * (1 + e), 415.0])
        assert sc.apply_variation(paper, {"observer.model_error.sigma[0]": e}) == alone
        (single,) = sweep(alone, [parse_vary("run.seed=0:0:lin:1")])
        for k, v in single.items():
            if k != "run.seed":
                assert row[k] == v or np.isnan(v) and np.isnan(row[k]), k
        assert row["theta_hat_bias_1_1"] != 0.0
    whole = sc.apply_variation(paper, {"observer.model_error.L": 0.1})
    assert whole.observed.L == pytest.approx((0.121, 0.099)) and whole.plant == paper.plant
    assert sc.apply_variation(paper, {"observer.model.m": 1500.0}).observed.m == 1500.0
    for key, said in (
        ("observer.model_error.mu.kind", "a model error is a number"),
        ("observer.model_error.sigmaa", "observer.model_error.sigmaa: unknown key"),
    ):
        with pytest.raises(sc.ScenarioError, match=said):
            sc.apply_variation(paper, {key: 0.1})


def test_phase_bias_is_the_mean_relative_error_over_each_phase_s_last_second():
    t = np.arange(0, 4.0, 0.01)
    theta = np.where(t[:, None] < 2.0, [[1.0, 0.5]], [[2.0, 0.25]])
    outside = (t < 0.9) | ((t > 2.0) & (t < 2.9))  # θ̂ 50 % off outside each phase's last second
    rel = np.where(outside[:, None], 0.5, 0.1 * np.sin(t[:, None]))
    tr = Trajectory(t=t, data={"theta": theta, "theta_hat": theta * (1 + rel)}, xi=np.zeros(2))
    first, second = phase_bias(tr, 1.0)
    w1, w2 = (t >= 0.99 - 1e-9) & (t < 2.0), t >= 2.99 - 1e-9
    np.testing.assert_allclose(first, [np.mean(0.1 * np.sin(t[w1]))] * 2, rtol=1e-12)
    np.testing.assert_allclose(second, [np.mean(0.1 * np.sin(t[w2]))] * 2, rtol=1e-12)


def test_a_map_axis_takes_a_parameter_s_error(paper):
    key = "observer.model_error.sigma[0]"
    assert maps.default_range(paper, key) == (-0.2, 0.2, False) and maps.current(paper, key) == 0.0
    axis = maps.axis(paper, key, -0.2, 0.2, 3, False)
    assert axis.values == (-0.2, 0.0, 0.2) and "sigma" in maps.map_key(key).label
    new = sc.apply_variation(paper, {key: 0.1})
    assert maps.current(new, key) == pytest.approx(0.1) and varied_key(key.partition("[")[0]) == "observer.model.sigma"


def test_the_observer_runs_its_model_as_it_would_on_a_log_of_the_plant(paper):
    """The observer of plant A with model B, and the observer of a plant B run on a log
    of A's measurements: the same observer on the same data, up to the log's sampling
    (a piece of the observer left on A's model would show at once)."""
    fine = paper.edits({"run.output_rate": 2000.0, "run.duration": 2.0})
    wrong = fine.edits({"observer.model.sigma": [198.0, 498.0], "observer.model.m": 1560.0})
    b = fine.edits({"vehicle.sigma": [198.0, 498.0], "vehicle.m": 1560.0})
    tr = sc.simulate_scenario(wrong)
    log = Measured(t=tr.t, U=tr.U, Y1=tr.Y1, Y2=tr.Y2)
    late = tr.t >= 0.5

    def off(scenario):
        e = sc.estimate_log(scenario, log)
        return max(np.abs(tr.data[k] - e.data[k])[late].max() / np.abs(tr.data[k]).max() for k in ESTIMATES[:2])

    # measured 1.5e-4 (θ̂) and 3.4e-7 (X̂) of their sizes, as the exact model's own round
    # trip (1.7e-4, 3.8e-7); the observer of A's model on the log is 20 % off
    assert off(b) < 3e-4 and off(fine) > 0.1
