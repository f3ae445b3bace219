"""The bundled scenarios: each documented, each runs headless; the full runs teach
what their header says (slow)."""

from __future__ import annotations

import numpy as np
import pytest

from rollobs_app.cli import main
from rollobs_app.core.metrics import convergence_times
from rollobs_app.scenario import bundled, load, simulate_scenario

pytestmark = pytest.mark.unit

LIBRARY = [
    "paper_mu_split",
    "speed_mismatch",
    "no_excitation",
    "lane_change",
    "sine_sweep",
    "noisy_sensors",
    "stribeck",
    "icy_road",
    "model_error_stiffness",
]


def test_the_library_is_complete_and_documented():
    found = bundled()
    assert set(LIBRARY) <= set(found)
    for name in found:
        text = found[name].read_text(encoding="utf-8")
        first = text.splitlines()[0]
        assert first.startswith(f"# {name} — "), f"{name}: header comment missing"
        assert "Teaches" in text or "teaches" in text, f"{name}: the header says what it teaches"
        sc = load(found[name])
        assert sc.meta.name == name
        desc = sc.meta.description
        assert desc and "\n" not in desc and len(desc) < 110, name


def test_rollobs_scenarios_lists_them(capsys):
    assert main(["scenarios"]) == 0
    out = capsys.readouterr().out.splitlines()
    for name in LIBRARY:
        line = next(ln for ln in out if ln.split()[0] == name)
        assert load(bundled()[name]).meta.description in line


@pytest.mark.parametrize("name", LIBRARY)
def test_each_runs_headless(name):
    """A short run of each (0.3 s, or up to the manoeuvre for the lane change)."""
    sc = load(bundled()[name])
    duration = 1.2 if name == "lane_change" else 0.3
    traj = simulate_scenario(sc.edit("run.duration", duration))
    assert traj.status == "finished", traj.message
    assert traj.t[-1] == pytest.approx(duration)
    for key, value in traj.data.items():
        assert np.all(np.isfinite(value)), f"{name}: {key} not finite"
    assert np.any(traj.U != 0.0) or name == "no_excitation"


def test_new_signals_drive_the_runs():
    lane = load(bundled()["lane_change"])
    assert lane.steering.front.kind == "lane_change"
    sweep = load(bundled()["sine_sweep"]).steering.front
    assert (sweep.kind, sweep.f0, sweep.f1) == ("chirp", 0.2, 3.0)
    icy = load(bundled()["icy_road"])
    mu = np.asarray(icy.plant.mu.value)
    assert np.allclose(mu / np.array([icy.friction.theta_1[0][1], icy.friction.theta_2[0][1]]), 1 / 3)
    noisy = load(bundled()["noisy_sensors"]).sensors
    assert noisy.sample_rate > 0 and min(noisy.noise_Y1) > 0 and min(noisy.noise_Y2) > 0
    assert load(bundled()["stribeck"]).plant.mu.kind == "stribeck"


# --- full runs: what each teaches ----------------------------------------------------
def full(name):
    return simulate_scenario(load(bundled()[name]))


def at(traj, t):
    return int(np.searchsorted(traj.t, t - 1e-9))


def test_lane_change_learns_only_while_excited():
    tr = full("lane_change")
    assert tr.pe_level[at(tr, 0.5)] == 0.0  # straight driving before the manoeuvre
    # frozen in the side lane: δ = 0, θ̂ barely moves between 2.6 s and 3.1 s
    assert np.abs(tr.theta_hat[at(tr, 3.1)] - tr.theta_hat[at(tr, 2.6)]).max() < 0.01
    assert tr.pe_level[at(tr, 3.5)] < 0.5 * tr.pe_level[at(tr, 2.0)]
    np.testing.assert_allclose(tr.theta_hat[-1], [1.2, 0.8], rtol=0.03)
    assert 1.0 < tr.pose[:, 2].max() < 2.0  # the side lane: ≈ 1.4 m over
    assert abs(tr.pose[-1, 2]) < 0.3  # and back


def test_sine_sweep_excitation_fades_at_high_frequency():
    tr = full("sine_sweep")
    assert tr.pe_level[at(tr, 9.0) :].max() < 0.2 * tr.pe_level[at(tr, 2.5) : at(tr, 4.5)].max()
    ph = convergence_times(tr, 0.02)
    assert ph[0]["t_converged"] is not None and ph[1]["t_converged"] is not None
    assert ph[1]["t_converged"] < 7.0  # the jump is tracked while the sweep is still slow


def test_icy_road_is_identified():
    tr = full("icy_road")
    np.testing.assert_allclose(tr.theta_hat[-1], [3.0, 3.0], rtol=0.01)
    ph = convergence_times(tr, 0.02)
    assert ph[0]["t_converged"] is not None and ph[0]["t_converged"] < 6.0
    assert np.abs(tr.X[:, 0]).max() < 1.0  # no spin: inside the grip envelope


def test_stribeck_still_converges():
    tr = full("stribeck")
    np.testing.assert_allclose(tr.theta_hat[at(tr, 4.9)], [1.2, 0.8], rtol=0.02)
    np.testing.assert_allclose(tr.theta_hat[-1], [0.6, 0.4], rtol=0.05)


def test_noisy_sensors_keep_the_states_but_bias_theta():
    tr = full("noisy_sensors")
    late = slice(at(tr, 1.0), None)
    assert np.median(tr.norm_err[late]) < 0.03 * tr.norm_err[0]  # states within a few %
    assert tr.norm_err[late].max() < 0.1 * tr.norm_err[0]
    err = np.abs(tr.theta_hat[at(tr, 4.9)] / np.array([1.2, 0.8]) - 1)
    assert err.max() > 0.05  # θ̂ visibly off, unlike the exact run
    assert np.all(np.isfinite(tr.theta_hat))


def test_no_excitation_fails_pe():
    tr = full("no_excitation")
    assert tr.pe_level[at(tr, 3.0) :].max() < 1e-3


def test_model_error_stiffness_biases_theta_hat_only_through_sigma():
    """The first phase (5 s): the stiffer tyres' θ̂ is the exact model's over 1.2, the
    heavier car's is the exact model's to the bit (docs/model-error.md)."""
    tr = simulate_scenario(load(bundled()["model_error_stiffness"]).edit("run.duration", 5.0))
    stiff, heavy = tr.variants["stiffness +20 %"], tr.variants["mass +20 %"]
    np.testing.assert_allclose(stiff.theta_hat[-1] * 1.2, tr.theta_hat[-1], rtol=3e-3)
    assert np.array_equal(heavy.theta_hat, tr.theta_hat)
    np.testing.assert_allclose(tr.theta_hat[-1], [1.2, 0.8], rtol=0.01)
