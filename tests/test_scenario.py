"""Scenario files: defaults, round trips, and one-line errors naming file, key and reason."""

import numpy as np
import pytest
from helpers import assert_one_line_error, rollobs, short

from rollobs_app import scenario as sc
from rollobs_app.core.problem import Event
from rollobs_app.models.vehicle.model import Vehicle
from rollobs_app.scenario import ScenarioError, simulate_scenario

pytestmark = pytest.mark.unit


def test_defaults_are_the_paper(paper):
    default = sc.loads("")
    assert default.plant == Vehicle() and default.observer == paper.observer
    assert default.friction == paper.friction and default.initial == paper.initial
    assert default.numerics == paper.numerics and default.run == paper.run
    assert paper.output_every == 2 and paper.steps == 20_000


def test_dumps_round_trip(paper):
    edited = paper.edits(
        {
            "observer.Gamma": [100.0, 200.0],
            "vehicle.mu.kind": "stribeck",
            "steering.rear.amplitude": [0.01],
            "steering.rear.omega": [3.0],
        }
    )
    again = sc.loads(edited.dumps())
    assert again == edited


def test_theta_edit_from_a_time(paper):
    s = paper.edit("friction.theta_1", 0.9, t=3.0)
    assert s.friction.theta_1 == ((0.0, 1.2), (3.0, 0.9))  # the later scheduled step is replaced
    assert s.friction.theta_2 == paper.friction.theta_2


@pytest.mark.parametrize(
    "text, key, reason",
    [
        ("[observer]\nrhoo = 3.0", "observer.rhoo", "unknown key"),
        ("[vehicle]\nm = -1300.0", "vehicle.m", "must be > 0"),
        ("[observer]\nL1 = [[10.0, 10.0], [10.0, 10.0]]", "observer.L1", "not Hurwitz"),
        ("[initial]\nX = [nan, 0.0]", "initial.X[0]", "must be finite"),
        ('[numerics]\nscheme = "upwind"\ndt = 1e-3', "numerics.dt", "CFL"),
        ('[vehicle]\nvx = "fast"', "vehicle.vx", "expected a number"),
        ("[run]\nduration = 1e9", "run.duration", "must be ≤"),
        ('[numerics]\nscheme = "spectral"', "numerics.scheme", "must be one of"),
        ("[friction]\ntheta_1 = [[1.0, 1.2]]", "friction.theta_1", "start at t = 0"),
        ("[friction]\ntheta_2 = [[0.0, 0.8], [5.0, -0.4]]", "friction.theta_2", "θ must be > 0"),
        ("vehicle = 3", "vehicle", "expected a table"),
        ("[steering.front]\namplitude = [0.1]", "steering.front", "omega has 0 entries"),
        ("[run]\noutput_rate = 300.0", "run.output_rate", "multiple of numerics.dt"),
        ("[observer\n", "", "not valid TOML"),
    ],
)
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


# A scenario file that is not UTF-8 (a code review found that it gave a traceback)
NOT_UTF8 = {
    "random bytes": bytes(np.random.default_rng(3).integers(128, 256, 400, dtype=np.uint8)),
    "UTF-16 with BOM": "[run]\nduration = 0.1\n".encode("utf-16"),
    "Latin-1": '[meta]\nname = "caf\xe9"\n'.encode("latin-1"),
    "cut inside a UTF-8 character": '[meta]\nname = "θ"\n'.encode()[:-4],
}


@pytest.mark.parametrize("kind", NOT_UTF8)
def test_a_scenario_that_is_not_utf8_is_one_line(tmp_path, kind):
    path = tmp_path / "bad.toml"
    path.write_bytes(NOT_UTF8[kind])
    with pytest.raises(ScenarioError) as e:
        sc.load(path)
    assert "\n" not in str(e.value) and str(e.value).startswith(str(path))
    for cmd in (
        ["run", str(path), "--quiet"],
        ["sweep", str(path), "--vary", "observer.rho=1:2:lin:2", "--export", str(tmp_path / "s.csv"), "--quiet"],
    ):
        assert_one_line_error(rollobs(*cmd), str(path))


def test_a_scenario_with_a_utf8_bom_loads(tmp_path):
    path = tmp_path / "bom.toml"
    path.write_bytes("[run]\nduration = 0.1\n".encode("utf-8-sig"))
    assert sc.load(path).run.duration == 0.1


# Edits a run cannot carry out mid-run
@pytest.mark.parametrize(
    "key,value",
    [("numerics.dt", 1e-3), ("run.pe_window", 0.5), ("run.profile_points", 21), ("numerics.scheme", "upwind")],
)
def test_an_event_that_cannot_change_mid_run_is_refused(key, value):
    with pytest.raises(ScenarioError, match=key.replace(".", r"\.")) as e:
        simulate_scenario(short(0.2), events=[Event(t=0.1, step=100, key=key, value=value)])
    assert "\n" not in str(e.value) and "mid-run" in str(e.value)


def test_an_event_the_run_can_carry_out_still_applies():
    tr = simulate_scenario(short(0.2), events=[Event(t=0.1, step=100, key="observer.rho", value=5.0)])
    assert tr.status == "finished" and tr.t[-1] == pytest.approx(0.2)
