"""Observer variants on one plant (issue 12, A, its core): ``[[observer.variant]]`` in a
scenario, run as one batch whose members share the plant, the steering, the sensors and
the seed; ``rollobs run``'s export with the variants' estimates in suffixed columns."""

import csv

import numpy as np
import pytest

from rollobs_app import scenario as sc
from rollobs_app.cli import main

VARIANTS = [{"name": "Γ ×10", "Gamma": [5e4, 5e4]}, {"name": "q = 10", "q": 10.0}]


@pytest.fixture(scope="module")
def base():
    return sc.load(sc.resolve("paper_mu_split")).edits(
        {"run.duration": 2.0, "sensors.noise_Y1": [0.01, 0.01], "sensors.noise_Y2": [5.0, 5.0], "run.seed": 3}
    )


@pytest.mark.unit
def test_variants_read_write_and_refuse_in_one_line(base, tmp_path):
    s = base.edit("observer.variant", VARIANTS)
    assert sc.loads(s.dumps()) == s and "[[observer.variant]]" in s.dumps()
    assert [(v.name, v.slug) for v in s.observer.variant] == [("Γ ×10", "Γ_10"), ("q = 10", "q_10")]
    (v1, s1), (v2, s2) = s.variants()
    assert s1.observer.Gamma == (5e4, 5e4) and s1.observer.q == base.observer.q and not s1.observer.variant
    assert s2.observer.q == 10.0 and s2.observer.Gamma == base.observer.Gamma
    assert s.main == base
    for variants, said in (
        ([{"name": "a", "Gamma": [-1.0, 1.0]}], "observer.variant[0].Gamma: must be > 0"),
        ([{"name": "a"}, {"name": "a"}], "observer.variant[1].name: 'a' is not a name of its own"),
        ([{"name": "a", "theta": 1}], "observer.variant[0].theta: unknown key"),
        ([{"name": "a/b"}], "observer.variant[0].name: must be 1 to 30"),
        ([{"name": f"v{i}"} for i in range(4)], "observer.variant: at most 3"),
    ):
        with pytest.raises(sc.ScenarioError) as e:
            base.edit("observer.variant", variants)
        assert said in str(e.value) and "\n" not in str(e.value)


@pytest.mark.unit
def test_variants_see_the_same_plant_and_each_equals_its_own_run(base):
    """One batch: the plant and the (noisy) measurements of every member are the main
    run's, to the bit; each variant's estimates are those of a run of its own scenario,
    to the bit (exactly comparable), and differ from the main observer's."""
    s = base.edit("observer.variant", VARIANTS)
    traj = sc.simulate_scenario(s)
    alone = sc.simulate_scenario(base)
    for key in ("X", "theta", "Y1", "Y2", "theta_hat", "X_hat", "norm_err", "z", "z_hat"):
        np.testing.assert_array_equal(traj.data[key], alone.data[key], err_msg=key)
    assert list(traj.variants) == ["Γ ×10", "q = 10"]
    for (_variant, vs), name in zip(s.variants(), traj.variants):
        v, own = traj.variants[name], sc.simulate_scenario(vs)
        for key in ("X", "Y1", "Y2"):  # the same plant, the same measurements
            np.testing.assert_array_equal(v.data[key], traj.data[key], err_msg=key)
        for key in ("theta_hat", "X_hat", "norm_err", "pe_level", "z_hat"):
            np.testing.assert_array_equal(v.data[key], own.data[key], err_msg=f"{name}: {key}")
        assert np.abs(v.theta_hat - traj.theta_hat).max() > 1e-3 or np.abs(v.X_hat - traj.X_hat).max() > 1e-3


@pytest.mark.unit
def test_run_exports_the_variants_in_suffixed_columns_and_summarises_each(base, tmp_path, capsys):
    s = base.edit("observer.variant", VARIANTS)
    toml, out = tmp_path / "v.toml", tmp_path / "v.csv"
    toml.write_text(s.dumps())
    assert main(["run", str(toml), "--export", str(out), "--quiet"]) == 0
    said = capsys.readouterr().out
    assert said.count("final θ̂") == 3 and "observer variant 'Γ ×10':" in said and "observer variant 'q = 10':" in said
    with open(out, newline="") as f:
        rows = list(csv.reader(f))
    head = rows[0]
    main_cols = [c for c in head if "__" not in c]
    for suffix in ("Γ_10", "q_10"):
        cols = [c for c in head if c.endswith(f"__{suffix}")]
        assert [c.rsplit("__", 1)[0] for c in cols] == [
            "vy_hat",
            "r_hat",
            "theta_hat_1",
            "theta_hat_2",
            "F_y1_hat",
            "F_y2_hat",
            "norm_hat",
            "norm_err",
            "pe_level",
            "lyapunov_V",
        ]
    assert "theta_1__Γ_10" not in head and "Y1_1__Γ_10" not in head  # the plant's and the sensors' are the main's
    traj = sc.simulate_scenario(s)
    j = head.index("theta_hat_1__Γ_10")
    np.testing.assert_allclose([float(r[j]) for r in rows[1:]], traj.variants["Γ ×10"].theta_hat[:, 0], rtol=1e-9)
    assert main_cols == list(sc.simulate_scenario(base).series())  # the main observer's, as without variants


@pytest.mark.integration
def test_a_recording_holds_the_variants_and_plays_them_back(base, tmp_path):
    """`run --rrd` records each variant's θ̂ and ‖(X̃, z̃)‖ beside the main observer's
    (float64: exact); the reader gives them back as ``.variants``, the replay's export
    has their columns, and the dashboard's playback draws them."""
    from rollobs_app.dashboard.playback import Playback
    from rollobs_app.io import rrd

    s = base.edit("observer.variant", VARIANTS)
    toml, out = tmp_path / "v.toml", tmp_path / "v.rrd"
    toml.write_text(s.dumps())
    assert main(["run", str(toml), "--rrd", str(out), "--quiet"]) == 0
    traj, ran = rrd.read(out), sc.simulate_scenario(s)
    idx = np.round(traj.t / s.numerics.dt / s.output_every).astype(int)
    assert list(traj.variants) == ["Γ ×10", "q = 10"]
    for name, v in traj.variants.items():
        np.testing.assert_array_equal(v.theta_hat, ran.variants[name].theta_hat[idx])
        np.testing.assert_array_equal(v.norm_err, ran.variants[name].norm_err[idx])
    assert {"theta_hat_1__Γ_10", "norm_err__q_10"} <= set(traj.series())
    pb = Playback(traj, "v.rrd")
    pb.seek(1.0)
    pb.pause()
    snap = pb.snapshot()
    assert snap.variants == ("Γ ×10", "q = 10") and snap.variant_window.shape == (len(snap.window), 6)
    np.testing.assert_array_equal(
        snap.variant_window[-1, :2], traj.variants["Γ ×10"].theta_hat[np.searchsorted(traj.t, snap.t)]
    )


@pytest.mark.unit
def test_a_variant_may_give_its_own_l1_or_q(base):
    gain = lambda q: np.asarray(base.edit("observer.q", q).problem().L1)[0].tolist()  # noqa: E731 (Hurwitz ones)
    main_l1 = base.edit("observer.L1", gain(40.0))
    s = main_l1.edit(
        "observer.variant", [{"name": "own L1", "L1": gain(30.0)}, {"name": "q", "q": 20.0}, {"name": "same"}]
    )
    (_, a), (_, b), (_, c) = s.variants()
    assert a.observer.L1 == tuple(map(tuple, gain(30.0)))
    assert b.observer.L1 is None and b.observer.q == 20.0  # its q is its gain
    assert c.observer.L1 == main_l1.observer.L1  # nothing set: the main observer's
    assert sc.loads(s.dumps()) == s
