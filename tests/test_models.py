"""The model seam (docs/architecture.md, "Models"): a scenario chooses its model, the
generic layers take what they need of it, and a second model of the class (the scalar
one) runs from a TOML file through `rollobs run`, a recording and a sweep, on both
engines alike."""

from __future__ import annotations

import ast
import csv

import numpy as np
import pytest
from helpers import ROOT, Result, assert_one_line_error, rollobs, rollobs_process

from rollobs_app import scenario as sc
from rollobs_app.errors import ScenarioError
from rollobs_app.models import DEFAULT, MODELS

SCALAR = ROOT / "scenarios" / "scalar_contact.toml"


def short(duration: float = 2.0, **changes) -> sc.Scenario:
    return sc.load(SCALAR).edits({"run.duration": duration, **changes})


# --- the scenario takes the model's tables ----------------------------------------------
@pytest.mark.unit
def test_every_existing_scenario_is_the_default_model_and_says_so_when_written():
    paper = sc.load(sc.resolve("paper_mu_split"))
    assert paper.model.name == DEFAULT == "single_track" and paper.section == "vehicle"
    assert sc.loads(paper.dumps()) == paper
    assert '[model]\nname = "single_track"' in paper.dumps()


@pytest.mark.unit
def test_the_scalar_model_has_its_own_tables_sizes_and_defaults():
    s = sc.default("scalar")
    assert (s.section, type(s.plant).__name__) == ("plant", "Plant")
    assert s.problem().system.nX == s.problem().system.nz == s.problem().system.nU == 1
    assert s.friction.schedules == (((0.0, 1.5), (4.0, 0.8)),) and s.steering.names() == ("u",)
    assert sc.loads(s.dumps()) == s and "[vehicle]" not in s.dumps()
    assert sc.load(SCALAR) == s.edit("meta.name", "scalar_contact").edits(
        {"meta.description": sc.load(SCALAR).meta.description, "run.duration": 8.0}
    )


@pytest.mark.unit
@pytest.mark.parametrize(
    "text, says",
    [
        ('[model]\nname = "scalr"', "model.name: unknown model 'scalr': did you mean 'scalar'?"),
        ('[model]\nname = "scalar"\n[initial]\nX = [1.0, 2.0]', "initial.X: the scalar model needs 1 value(s), got 2"),
        ('[model]\nname = "scalar"\n[observer]\nGamma = [1.0, 2.0]', "observer.Gamma: the scalar model needs 1"),
        ('[model]\nname = "scalar"\n[vehicle]\nvx = 3.0', "vehicle: unknown key"),
        ('[model]\nname = "scalar"\n[friction]\ntheta_2 = [[0.0, 1.0]]', "friction.theta_2: unknown key"),
        ('[model]\nname = "scalar"\n[steering.front]\nkind = "sines"', "steering.front: unknown key"),
        ('[model]\nname = "scalar"\n[plant]\nlam = -1.0', "plant.lam: must be > 0"),
        ("[plant]\nlam = 1.0", "plant: unknown key (the single_track model's parameters are [vehicle])"),
        ("[initial]\nz = [0.1]", "initial.z: the single_track model needs 2 value(s), got 1"),
    ],
)
def test_a_scenario_of_the_wrong_size_or_model_is_one_line_naming_the_key(text, says):
    with pytest.raises(ScenarioError) as e:
        sc.loads(text, source="bad.toml")
    assert says in str(e.value) and "\n" not in str(e.value)


@pytest.mark.unit
def test_edits_and_key_paths_reach_the_model_tables():
    s = short()
    assert s.value("plant.lam") == 100.0
    assert s.edit("plant.lam", 50.0).plant.lam == 50.0
    jumped = s.edit("friction.theta_1", 0.5, t=1.0)
    assert jumped.friction.theta_1 == ((0.0, 1.5), (1.0, 0.5))
    with pytest.raises(ScenarioError, match="friction.theta_2: unknown key"):
        s.edit("friction.theta_2", 0.5, t=1.0)
    paper = sc.load(sc.resolve("paper_mu_split"))
    assert paper.edit("vehicle.vx", 15.0).plant.vx == 15.0 and paper.value("vehicle.vx") == 20.0


# --- the generic layers name no vehicle -------------------------------------------------
GENERIC = ("scenario", "io", "sweep", "cli")
VEHICLE_WORDS = ("front", "rear", "v_y", "vy", "delta_1", "theta_2", "theta_hat_2", "spread_2", "axle", "vx")


@pytest.mark.unit
def test_the_generic_layers_name_no_state_input_or_patch_of_the_vehicle():
    """No name, attribute or string in code (docstrings and comments aside) of the generic
    layers says front, rear, v_y, … : what a model names comes from the model."""
    bad = []
    for layer in GENERIC:
        for path in sorted((ROOT / "rollobs_app" / layer).rglob("*.py")):
            tree = ast.parse(path.read_text(encoding="utf-8"))
            docs = {
                id(n.body[0].value)
                for n in ast.walk(tree)
                if isinstance(n, (ast.Module, ast.FunctionDef, ast.ClassDef, ast.AsyncFunctionDef))
                and n.body
                and isinstance(n.body[0], ast.Expr)
                and isinstance(n.body[0].value, ast.Constant)
            }
            for node in ast.walk(tree):
                if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docs:
                    words = node.value
                elif isinstance(node, ast.Name):
                    words = node.id
                elif isinstance(node, ast.Attribute):
                    words = node.attr
                else:
                    continue
                hits = [w for w in VEHICLE_WORDS if w in words.replace("vx_hat_ratio", "").split(".")]
                hits += [w for w in ("front", "rear", "axle", "v_y") if w in words.lower()]
                if hits and "vx_hat_ratio" not in words:
                    bad.append(f"{path.relative_to(ROOT)}:{node.lineno}: {words[:60]!r}")
    assert not bad, "\n".join(bad)


# --- the scalar model end to end ---------------------------------------------------------
@pytest.mark.integration
def test_the_scalar_model_runs_exports_records_and_replays(tmp_path):
    out, rrd, again = tmp_path / "run.csv", tmp_path / "run.rrd", tmp_path / "again.csv"
    r = rollobs("run", SCALAR, "--export", out, "--rrd", rrd)
    assert r.returncode == 0, r.stderr
    assert "final θ̂ = [0.8000]   (θ = [0.8000])" in r.stdout  # θ̂ follows the jump 1.5 → 0.8 at t = 4 s
    with out.open() as f:
        rows = list(csv.reader(f))
    assert rows[0] == [
        "t", "x", "x_hat", "u", "du", "theta_1", "theta_hat_1", "F", "F_hat", "Y1_1", "Y2_1",
        "norm_true", "norm_hat", "norm_err", "pe_level", "lyapunov_V",
    ]  # fmt: skip
    assert len(rows) == 1 + 8001  # the header, and 8 s at 1 kHz
    r = rollobs("replay", rrd, "--export", again)
    assert r.returncode == 0, r.stderr
    rec, run = np.loadtxt(again, delimiter=",", skiprows=1), np.loadtxt(out, delimiter=",", skiprows=1)
    idx = np.searchsorted(run[:, 0], rec[:, 0] - 1e-12)
    np.testing.assert_array_equal(rec, run[idx])  # the recording holds the run's numbers exactly
    r = rollobs("replay", rrd, "--summary")
    assert r.returncode == 0 and "converged 0.856 s after the change (t = 4.856 s" in r.stdout, r.stdout + r.stderr


@pytest.mark.integration
def test_the_scalar_model_estimates_on_its_own_export(tmp_path):
    log, summary = tmp_path / "log.csv", tmp_path / "summary.csv"
    assert rollobs("run", SCALAR, "--export", log).returncode == 0
    r = rollobs("estimate", log, log, "--scenario", SCALAR, "--summary", summary)
    assert r.returncode == 0, r.stderr
    assert f"{log}: ok, final θ̂ = [0.8000]" in r.stdout
    with summary.open() as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0])[:4] == ["log", "status", "theta_hat_1", "spread_1"] and len(rows) == 2
    assert abs(float(rows[0]["theta_hat_1"]) - 0.8) < 1e-3


@pytest.mark.integration
def test_the_scalar_model_sweeps_and_the_larger_gain_converges_sooner(tmp_path):
    out = tmp_path / "sweep.csv"
    r = rollobs("sweep", SCALAR, "--vary", "observer.Gamma=500:4000:log:2", "--export", out)
    assert r.returncode == 0, r.stderr
    with out.open() as f:
        rows = list(csv.DictReader(f))
    assert [float(row["observer.Gamma"]) for row in rows] == [500.0, 4000.0]
    assert all(row["status"] == "finished" for row in rows)
    assert float(rows[1]["t_conv_since_change_2"]) < float(rows[0]["t_conv_since_change_2"])


@pytest.mark.integration
@pytest.mark.parametrize("k2", [0.0, 40.0])
def test_the_scalar_model_is_the_same_on_both_engines(k2):
    runs = {e: sc.simulate_scenario(short(3.0, **{"numerics.engine": e, "plant.k2": k2})) for e in ("numpy", "numba")}
    a, b = (dict(r.series()) for r in runs.values())
    assert a.keys() == b.keys()
    for name in a:
        scale = max(float(np.max(np.abs(a[name]))), 1e-300)
        assert float(np.max(np.abs(a[name] - b[name]))) <= 1e-10 * scale, name


@pytest.mark.unit
def test_the_trailing_edge_weight_adds_k2_z1_to_the_force():
    """F = ∫ K1 z dξ + k2 z(1): at t = 0 the profile is z0 = 0.05 everywhere, so k2 = 40
    adds 40 · 0.05 = 2 to F and nothing else."""
    F = {
        k2: sc.simulate_scenario(short(0.01, **{"plant.k2": k2, "numerics.engine": "numpy"})).data["K1z"]
        for k2 in (0, 40)
    }
    assert F[40][0, 0] - F[0][0, 0] == pytest.approx(2.0, rel=1e-12)


@pytest.mark.integration
def test_the_lecture_refuses_a_model_its_steps_are_not_for_in_one_line():
    # a process: were it not refused, it would serve (tests/test_dashboard.py serves the scalar model)
    r = rollobs_process("serve", SCALAR, "--lecture", "--port", "0")
    assert_one_line_error(Result(r.returncode, r.stdout, r.stderr), "the lecture's steps are the paper's experiments")


@pytest.mark.unit
def test_every_model_is_registered_under_its_own_name():
    assert all(name == m.name for name, m in MODELS.items())
