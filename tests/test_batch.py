"""Batched runs equal single runs; sweep grids; the sweep CSV."""

import math

import numpy as np
import pytest
from conftest import ROOT
from helpers import short

from rollobs_app import scenario as sc
from rollobs_app import sweep as batch
from rollobs_app.cli import main
from rollobs_app.core.metrics import convergence_times
from rollobs_app.core.simulation import Simulation
from rollobs_app.scenario import ScenarioError, apply_variation, load, simulate_batch, simulate_scenario

pytestmark = pytest.mark.unit

COMPARED = (
    "X",
    "X_hat",
    "theta",
    "theta_hat",
    "U",
    "Y1",
    "Y2",
    "norm_true",
    "norm_hat",
    "norm_err",
    "lyapunov_V",
    "z",
    "z_hat",
)

# what the batch may vary: gains, θ (values and jump time), steering, initial state, vehicle, seed
VARIATIONS = [
    {},
    {"observer.Gamma": [2000.0, 2000.0]},
    {"observer.Gamma[1]": 20000.0, "observer.rho": 5.0},
    {"observer.q": 20.0, "observer.psi": 10.0},
    {"friction.theta_1": [[0.0, 1.0], [0.13, 0.5]], "friction.theta_2": [[0.0, 0.7], [0.2, 0.3]]},
    {"steering.front.amplitude": [0.08, 0.02]},
    {"steering.front.amplitude[1]": 0.0},
    {"initial.X": [1.0, 0.2], "initial.theta_hat": [0.5, 0.5]},
    {"vehicle.m": 1500.0},
]


def on_scheme(scheme="characteristics", duration=0.25, **extra):
    """The paper run, shortened, on ``scheme`` (an odd segments_per_step fixes the
    substep count to 1)."""
    if scheme == "upwind":
        extra.update({"numerics.scheme": "upwind", "numerics.dt": 1e-4, "numerics.dxi": 0.05})
    return short(duration, base="paper_mu_split", edits=extra)


def max_diff(a, b):
    out = {}
    for k in COMPARED:
        out[k] = float(np.max(np.abs(np.asarray(a.data[k]) - np.asarray(b.data[k]))))
    out["t"] = float(np.max(np.abs(a.t - b.t)))
    return out


def assert_batch_equals_singles(base, variations, tol=1e-10):
    trajs = simulate_batch(base, variations)
    assert len(trajs) == len(variations)
    for var, tb in zip(variations, trajs):
        single = simulate_scenario(apply_variation(base, var))
        assert tb.t.shape == single.t.shape
        diff = max_diff(tb, single)
        assert max(diff.values()) <= tol, (var, {k: v for k, v in diff.items() if v > tol})
    return trajs


@pytest.mark.parametrize("scheme", ["characteristics", "upwind"])
def test_batch_equals_single_runs(scheme):
    base = on_scheme(scheme, **({"numerics.segments_per_step": 33} if scheme == "characteristics" else {}))
    trajs = assert_batch_equals_singles(base, VARIATIONS)
    # every variation reaches the numbers: all members end with different θ̂
    finals = {tuple(t.theta_hat[-1]) for t in trajs}
    assert len(finals) == len(VARIATIONS)
    assert trajs[4].theta[-1].tolist() == [0.5, 0.3] and trajs[0].theta[-1].tolist() == [1.2, 0.8]


def test_batch_equals_single_runs_with_noise_and_seeds():
    """Each member draws its sensor noise from its own seed, as a single run does."""
    base = on_scheme(
        "characteristics",
        **{"numerics.segments_per_step": 33, "sensors.noise_Y1": [0.02, 0.02], "sensors.noise_Y2": [0.5, 0.5]},
    )
    variations = [{"run.seed": 0}, {"run.seed": 7}, {"run.seed": 7, "observer.Gamma[0]": 1000.0}, {"run.seed": 123}]
    trajs = assert_batch_equals_singles(base, variations)
    y1 = [t.Y1 for t in trajs]
    assert not np.allclose(y1[0], y1[1])  # different seeds, different noise
    np.testing.assert_array_equal(y1[1], y1[2])  # same seed and plant: the same measured Y1


def test_batch_equals_single_runs_default_adaptive_substeps():
    """With adaptive substeps each member takes the substeps it would take alone, and
    the members' noise stays their own while groups of them step apart."""
    trajs = assert_batch_equals_singles(on_scheme(), VARIATIONS)
    assert len({tuple(t.theta_hat[-1]) for t in trajs}) == len(VARIATIONS)
    noisy = on_scheme(duration=0.1, **{"sensors.noise_Y1": [0.02, 0.02], "sensors.noise_Y2": [0.5, 0.5]})
    assert_batch_equals_singles(
        noisy,
        [{"run.seed": 1}, {"run.seed": 2, "observer.Gamma[0]": 20000.0}, {"run.seed": 3, "friction.theta_1": 2.0}],
    )
    held = noisy.edits({"sensors.sample_rate": 250.0})
    assert_batch_equals_singles(held, [{"run.seed": 1}, {"run.seed": 2, "friction.theta_1": 2.0}])


def test_fields_keep_only_named_outputs_with_the_same_values():
    base = on_scheme(**{"numerics.segments_per_step": 33})
    full = simulate_batch(base, VARIATIONS[:3])
    light = simulate_batch(base, VARIATIONS[:3], fields=batch.SWEEP_FIELDS, block=7)
    for f, lt in zip(full, light):
        assert set(lt.data) == set(batch.SWEEP_FIELDS)
        for k in batch.SWEEP_FIELDS:
            np.testing.assert_array_equal(lt.data[k], f.data[k])
        np.testing.assert_array_equal(lt.t, f.t)


def test_batch_rejects_settings_that_must_be_shared():
    base = on_scheme()
    with pytest.raises(ScenarioError, match="numerics"):
        simulate_batch(base, [{}, {"numerics.dt": 2.5e-4}])
    with pytest.raises(ScenarioError, match="sensors.sample_rate"):
        simulate_batch(base, [{}, {"sensors.sample_rate": 50.0}])
    with pytest.raises(ScenarioError, match="at least one"):
        simulate_batch(base, [])


# --- variations and grids --------------------------------------------------------------------
def test_apply_variation_paths(paper):
    v = apply_variation
    assert v(paper, {"observer.Gamma": 100.0}).observer.Gamma == (100.0, 100.0)
    assert v(paper, {"observer.Gamma[1]": 100.0}).observer.Gamma == (5000.0, 100.0)
    assert v(paper, {"observer.Gamma[0]": 1.0, "observer.Gamma[1]": 2.0}).observer.Gamma == (1.0, 2.0)
    assert v(paper, {"friction.theta_1[1]": 0.3}).friction.theta_1 == ((0.0, 1.2), (5.0, 0.3))
    assert v(paper, {"friction.theta_2": 0.5}).friction.theta_2 == ((0.0, 0.5),)
    assert v(paper, {"steering.front.amplitude[0]": 0.1}).steering.front.amplitude == (0.1, 0.01)
    seeded = v(paper, {"run.seed": 3.0})
    assert seeded.run.seed == 3 and isinstance(seeded.run.seed, int)
    with pytest.raises(ScenarioError, match="observer.nope"):
        v(paper, {"observer.nope": 1.0})
    with pytest.raises(ScenarioError, match="out of range"):
        v(paper, {"observer.Gamma[2]": 1.0})
    with pytest.raises(ScenarioError, match="cannot be indexed"):
        v(paper, {"observer.rho[0]": 1.0})
    with pytest.raises(ScenarioError, match="integer"):
        v(paper, {"run.seed": 1.5})
    with pytest.raises(ScenarioError, match="Gamma"):
        v(paper, {"observer.Gamma": -1.0})  # the scenario's own validation


def test_parse_vary_spacings():
    g = batch.parse_vary("observer.Gamma=100:10000:log:3")
    assert g.key == "observer.Gamma"
    np.testing.assert_allclose(g.values, [100.0, 1000.0, 10000.0])
    lin = batch.parse_vary("observer.rho=1:2:lin:5")
    np.testing.assert_allclose(lin.values, [1.0, 1.25, 1.5, 1.75, 2.0])
    assert batch.parse_vary("run.seed=4:9:lin:1").values == (4.0,)


@pytest.mark.parametrize(
    "text, match",
    [
        ("observer.Gamma=1:2:log", "expected KEY=START:STOP"),
        ("observer.Gamma", "expected KEY=START:STOP"),
        ("observer.Gamma=a:2:lin:3", "numbers"),
        ("observer.Gamma=1:2:cubic:3", "log or lin"),
        ("observer.Gamma=0:2:log:3", "> 0"),
        ("observer.Gamma=1:2:lin:0", "≥ 1"),
        ("observer.Gamma=1:2:lin:x", "integer"),
        ("observer.Gamma=1:inf:lin:2", "finite"),
    ],
)
def test_parse_vary_errors(text, match):
    with pytest.raises(ScenarioError, match=match):
        batch.parse_vary(text)


def test_grid_is_the_full_product_last_fastest():
    a = batch.Vary("observer.rho", (1.0, 2.0))
    b = batch.Vary("observer.Gamma", (10.0, 20.0, 30.0))
    g = batch.grid([a, b])
    assert len(g) == 6
    assert g[0] == {"observer.rho": 1.0, "observer.Gamma": 10.0}
    assert g[1] == {"observer.rho": 1.0, "observer.Gamma": 20.0}
    assert g[5] == {"observer.rho": 2.0, "observer.Gamma": 30.0}
    with pytest.raises(ScenarioError, match="twice"):
        batch.grid([a, a])


# --- the sweep CSV --------------------------------------------------------------------------
def test_sweep_command_writes_one_row_per_variation(tmp_path):
    scen = tmp_path / "short.toml"
    base = load(ROOT / "scenarios" / "paper_mu_split.toml").edits(
        {
            "run.duration": 0.4,
            "friction.theta_1": [[0.0, 1.2], [0.2, 0.6]],
            "friction.theta_2": [[0.0, 0.8], [0.2, 0.4]],
            "numerics.segments_per_step": 33,
        }
    )
    scen.write_text(base.dumps())
    out = tmp_path / "sweep.csv"
    code = main(
        [
            "sweep",
            str(scen),
            "--vary",
            "observer.Gamma=1000:100000:log:3",
            "--vary",
            "observer.rho=10:30:lin:2",
            "--export",
            str(out),
            "--quiet",
            "--tol",
            "0.05",
        ]
    )
    assert code == 0
    lines = out.read_text().splitlines()
    header = lines[0].split(",")
    assert header == [
        "observer.Gamma",
        "observer.rho",
        "status",
        "t_conv_since_change_1",
        "t_conv_since_change_2",
        "rms_state_err",
        "rms_norm_err",
        "theta_hat_err_final_1",
        "theta_hat_err_final_2",
        "theta_hat_relerr_final",
        "rms_theta_hat_err_last_1s",
        "theta_hat_bias_1_1",
        "theta_hat_bias_1_2",
        "theta_hat_bias_2_1",
        "theta_hat_bias_2_2",
    ]
    rows = [dict(zip(header, line.split(","))) for line in lines[1:]]
    assert len(rows) == 6
    assert [float(r["observer.Gamma"]) for r in rows[::2]] == pytest.approx([1000.0, 10000.0, 100000.0])
    assert [float(r["observer.rho"]) for r in rows[:2]] == [10.0, 30.0]
    # every row is what a single run of its settings gives
    for r in rows:
        single = simulate_scenario(
            base.edits({"observer.Gamma": [float(r["observer.Gamma"])] * 2, "observer.rho": float(r["observer.rho"])})
        )
        assert r["status"] == "finished"
        for k, ph in enumerate(convergence_times(single, 0.05), start=1):
            got = float(r[f"t_conv_since_change_{k}"])
            want = math.nan if ph["t_converged"] is None else ph["t_converged"] - ph["t_start"]
            assert (math.isnan(got) and math.isnan(want)) or got == pytest.approx(want, abs=1e-9)
        rms = np.sqrt(np.mean(np.sum((single.X - single.X_hat) ** 2, axis=1)))
        assert float(r["rms_state_err"]) == pytest.approx(rms, rel=1e-8)
        assert float(r["rms_norm_err"]) == pytest.approx(np.sqrt(np.mean(single.norm_err**2)), rel=1e-8)
        d = single.theta_hat[-1] - single.theta[-1]
        assert float(r["theta_hat_err_final_1"]) == pytest.approx(d[0], rel=1e-8, abs=1e-12)
        assert float(r["theta_hat_relerr_final"]) == pytest.approx(np.linalg.norm(d) / np.linalg.norm(single.theta[-1]))
    # a larger Γ adapts faster: the final θ̂ error falls along the Γ axis (at ρ = 10)
    errs = [float(r["theta_hat_relerr_final"]) for r in rows[::2]]
    assert errs[0] > errs[1] > errs[2]


def test_sweep_command_errors_are_one_line(tmp_path, capsys):
    code = main(
        ["sweep", "paper_mu_split", "--vary", "observer.Gamma=1:2:cubic:2", "--export", str(tmp_path / "s.csv")]
    )
    assert code == 2
    err = capsys.readouterr().err
    assert err.startswith("rollobs: error: --vary") and err.count("\n") == 1
    code = main(["sweep", "paper_mu_split", "--vary", "observer.nope=1:2:lin:2", "--export", str(tmp_path / "s.csv")])
    assert code == 2 and "observer.nope" in capsys.readouterr().err
    assert not (tmp_path / "s.csv").exists()


# problem_batch took the first member's shared values (a code review found it)
@pytest.mark.parametrize("key,value", [("sensors.sample_rate", 50.0), ("lyapunov.gamma", 2.0), ("lyapunov.alpha", 0.5)])
def test_problem_batch_refuses_members_that_differ_in_a_shared_key(key, value):
    a = short(0.05)
    with pytest.raises(ScenarioError, match=key.replace(".", r"\.")):
        sc.problem_batch([a, a.edit(key, value)])


NOISY = "[sensors]\nnoise_Y1 = [0.05, 0.05]\nnoise_Y2 = [1.0, 1.0]\n"


def test_problem_batch_gives_each_member_its_own_seed():
    members = [short(0.05, NOISY).edit("run.seed", s) for s in (4, 9)]
    sim = Simulation(sc.problem_batch(members))
    assert sim.step(50)
    for b, m in enumerate(members):
        single = Simulation(m.problem())
        assert single.step(50)
        np.testing.assert_array_equal(sim.raw()["Y1"][b], single.raw()["Y1"][0])


def test_batch_members_with_different_substeps_draw_their_own_noise():
    """Sample and hold faster than 1/dt: a member taking more substeps draws more samples;
    each member's noise must still be its single run's (members shared the noise
    generator's end state, before a code review found it)."""
    base = short(0.05, NOISY + "sample_rate = 4000.0\n")
    calm = base.edits({"initial.X": [0.0, 0.0], "initial.z": [0.0, 0.0], "run.seed": 1})
    members = [base, calm]  # the paper's transient takes up to 32 substeps, the calm start 1
    sim = Simulation(sc.problem_batch(members), engine="numpy")  # the NumPy engine splits such a step in groups
    mixed = 0
    while sim.t < 0.05 - 1e-9:
        sim.step(1)
        mixed += len(set(sim.substeps.tolist())) > 1
    assert mixed > 0  # the case: steps whose members take different substep counts
    for engine in ("numpy", "numba"):
        on = [m.edits({"numerics.engine": engine}) for m in members]
        trajs = simulate_batch(on[0], on)
        for m, tb in zip(on, trajs):
            single = simulate_scenario(m)
            np.testing.assert_allclose(tb.Y1, single.Y1, rtol=0, atol=1e-12)
            np.testing.assert_allclose(tb.theta_hat, single.theta_hat, rtol=0, atol=1e-10)
