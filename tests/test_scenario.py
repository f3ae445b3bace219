"""Scenario files: defaults, round trips, and one-line errors naming file, key and reason."""

import numpy as np
import pytest

from rollobs_app import scenario as sc
from rollobs_app.vehicle.model import Vehicle


def test_defaults_are_the_paper(paper):
    default = sc.loads("")
    assert default.vehicle == Vehicle() and default.observer == paper.observer
    assert default.friction == paper.friction and default.initial == paper.initial
    assert default.numerics == paper.numerics and default.run == paper.run
    assert paper.output_every == 2 and paper.steps == 20_000


def test_dumps_round_trip(paper):
    edited = paper.edits({"observer.Gamma": [100.0, 200.0], "vehicle.mu.kind": "stribeck",
                          "steering.rear.amplitude": [0.01], "steering.rear.omega": [3.0]})
    again = sc.loads(edited.dumps())
    assert again == edited


def test_theta_edit_from_a_time(paper):
    s = paper.edit("friction.theta_1", 0.9, t=3.0)
    assert s.friction.theta_1 == ((0.0, 1.2), (3.0, 0.9))  # the later scheduled step is replaced
    assert s.friction.theta_2 == paper.friction.theta_2


@pytest.mark.parametrize("text, key, reason", [
    ("[observer]\nrhoo = 3.0", "observer.rhoo", "unknown key"),
    ("[vehicle]\nm = -1300.0", "vehicle.m", "must be > 0"),
    ("[observer]\nL1 = [[10.0, 10.0], [10.0, 10.0]]", "observer.L1", "not Hurwitz"),
    ("[initial]\nX = [nan, 0.0]", "initial.X[0]", "must be finite"),
    ("[numerics]\nscheme = \"upwind\"\ndt = 1e-3", "numerics.dt", "CFL"),
    ("[vehicle]\nvx = \"fast\"", "vehicle.vx", "expected a number"),
    ("[run]\nduration = 1e9", "run.duration", "must be ≤"),
    ("[numerics]\nscheme = \"spectral\"", "numerics.scheme", "must be one of"),
    ("[friction]\ntheta_1 = [[1.0, 1.2]]", "friction.theta_1", "start at t = 0"),
    ("[friction]\ntheta_2 = [[0.0, 0.8], [5.0, -0.4]]", "friction.theta_2", "θ must be > 0"),
    ("vehicle = 3", "vehicle", "expected a table"),
    ("[steering.front]\namplitude = [0.1]", "steering.front", "omega has 0 entries"),
    ("[run]\noutput_rate = 300.0", "run.output_rate", "multiple of numerics.dt"),
    ("[observer\n", "", "not valid TOML"),
])
def test_bad_scenarios_one_line(tmp_path, text, key, reason):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(sc.ScenarioError) as err:
        sc.load(path)
    msg = str(err.value)
    assert "\n" not in msg
    assert msg.startswith(f"{path}: {key}") and reason in msg, msg


def test_missing_file():
    with pytest.raises(sc.ScenarioError, match="cannot read"):
        sc.load("/nonexistent/x.toml")


def test_bundled_scenarios_all_load():
    found = sc.bundled()
    assert {"paper_mu_split", "speed_mismatch", "no_excitation"} <= set(found)
    for name, path in found.items():
        s = sc.load(path)
        assert s.meta.description, name
        assert path.read_text().startswith("#"), f"{name} needs a header comment"


def test_problem_batch_stacks_members(paper):
    members = [paper.edit("observer.rho", r) for r in (10.0, 20.0, 40.0)]
    p = sc.problem_batch(members)
    assert p.system.A1.shape == (3, 2, 2)
    np.testing.assert_array_equal(np.asarray(p.rho)[:, 0], [10.0, 20.0, 40.0])
    with pytest.raises(sc.ScenarioError, match="same for every run"):
        sc.problem_batch([paper, paper.edit("numerics.dt", 2.5e-4)])


def test_a_scenario_pickles_and_deep_copies(paper):
    """Its cached Problem holds closures; the scenario travels as its plain data."""
    import copy
    import pickle

    edited = paper.edits({"observer.rho": 7.0, "vehicle.mu.kind": "stribeck"})
    again = pickle.loads(pickle.dumps(edited))
    assert again == edited and again.problem() is not None
    assert copy.deepcopy(edited) == edited
