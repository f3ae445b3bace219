"""Invariants checked on generated cases (hypothesis): the observer's Lyapunov functional
decays when θ̂ is held at θ (Theorem 3.2's premise), the estimator stays finite, and
malformed scenarios are refused in one line or run."""

import math
import os

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from rollobs_app import scenario as sc
from rollobs_app.scenario import simulate_scenario

pytestmark = pytest.mark.unit

# no shrinking: a failing case is printed as generated (each example is a simulation);
# derandomised, so CI tries the same cases every run (HYPOTHESIS_RANDOM=1 explores anew)
RANDOM = bool(os.environ.get("HYPOTHESIS_RANDOM"))
PHASES = [Phase.explicit, Phase.reuse, Phase.generate]
FAST = settings(
    max_examples=12,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
    phases=PHASES,
    derandomize=not RANDOM,
)


@FAST
@given(
    vy=st.floats(-3, 3),
    r=st.floats(-0.5, 0.5),
    z=st.floats(0.0, 0.3),
    vy_hat=st.floats(-3, 3),
    theta1=st.floats(0.3, 3.0),
    theta2=st.floats(0.3, 3.0),
)
def test_lyapunov_decays_with_theta_hat_at_theta(vy, r, z, vy_hat, theta1, theta2):
    s = sc.Scenario().edits(
        {
            "initial.X": [vy, r],
            "initial.z": [z, z],
            "initial.X_hat": [vy_hat, 0.0],
            "initial.theta_hat": [theta1, theta2],
            "friction.theta_1": [[0.0, theta1]],
            "friction.theta_2": [[0.0, theta2]],
            "observer.Gamma": [1e-12, 1e-12],  # θ̂ stays at θ
            "run.duration": 0.3,
            # V is a Lyapunov functional for γ large against the coupling |G1 K1|²/q (the proof's
            # condition); with the default γ = 1 it can rise while z̃ drives X̃
            "lyapunov.gamma": 1000.0,
        }
    )
    tr = simulate_scenario(s)
    V = tr.lyapunov_V
    assert np.all(np.abs(tr.theta_hat - tr.theta) < 1e-9)
    # V never grows beyond the floor where plant and observer, integrated by different
    # rules, differ by their O(Δt²) discretisation errors (V ~ 1e-13 from equal states)
    assert np.all(np.diff(V) <= 1e-9 * V[0] + 1e-12)
    if V[0] > 1e-6:
        assert V[-1] < 1e-3 * V[0]


@FAST
@given(rho=st.floats(0.5, 500.0), psi=st.floats(0.5, 500.0), gamma=st.floats(1.0, 1e6), amp=st.floats(0.0, 0.1))
def test_estimator_stays_finite_for_any_positive_gains(rho, psi, gamma, amp):
    s = sc.Scenario().edits(
        {
            "observer.rho": rho,
            "observer.psi": psi,
            "observer.Gamma": [gamma, gamma],
            "steering.front.amplitude": [amp, 0.01],
            "run.duration": 0.5,
        }
    )
    tr = simulate_scenario(s)
    assert tr.status == "finished"
    assert np.all(np.isfinite(tr.theta_hat)) and np.all(np.isfinite(tr.pe_level))
    assert np.all((tr.pe_level >= -1e-12) & (tr.pe_level <= 1.0 + 1e-12))


# --- malformed scenarios ------------------------------------------------------------------
KEYS = {  # key path → a valid value, so that mutations are about one key at a time
    "vehicle.vx": 20.0,
    "vehicle.m": 1300.0,
    "vehicle.L": [0.11, 0.09],
    "vehicle.mu.kind": "constant",
    "friction.theta_1": [[0.0, 1.2]],
    "initial.X": [3.0, -0.4],
    "observer.q": 50.0,
    "observer.rho": 20.0,
    "observer.Gamma": [5000.0, 5000.0],
    "observer.L1": [[10.0, -20.0], [5.0, 5.0]],
    "steering.front.amplitude": [0.05],
    "sensors.sample_rate": 0.0,
    "numerics.dt": 1e-3,
    "numerics.scheme": "characteristics",
    "run.duration": 0.05,
    "run.output_rate": 1000.0,
}
BAD_VALUES = st.one_of(
    st.sampled_from([-1.0, 0.0, math.nan, math.inf, -math.inf, 1e300, -1e-300, "text", True, [], [1.0], {}]),
    st.integers(-10, 10),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=5),
    st.lists(st.floats(allow_nan=True), max_size=3),
)


@settings(max_examples=300, deadline=None, phases=PHASES, derandomize=not RANDOM)
@given(
    key=st.sampled_from(sorted(KEYS) + ["vehicle.mass", "observer", "nonsense.key", "run.duration.x"]),
    value=BAD_VALUES,
    drop_table=st.booleans(),
)
def test_malformed_scenarios_fail_in_one_line_or_run(key, value, drop_table, tmp_path_factory):
    data = sc.to_dict(sc.Scenario().edit("run.duration", 0.05))
    *parents, leaf = key.split(".")
    node = data
    for part in parents:
        if not isinstance(node.get(part, {}), dict):
            break  # the path runs into a value: the case sets nothing new
        node = node.setdefault(part, {})
    else:
        node[leaf] = value
    if drop_table:
        data.pop("observer", None)
    try:
        text = sc.dumps_toml(data)
    except TypeError:
        return  # a value TOML itself cannot hold (generated dicts in arrays)
    path = tmp_path_factory.mktemp("h") / "case.toml"
    path.write_text(text)
    try:
        s = sc.load(path)
    except sc.ScenarioError as e:
        msg = str(e)
        assert "\n" not in msg and msg.startswith(str(path)), msg
        return
    tr = simulate_scenario(s)  # valid: it must run (or report divergence), never raise
    assert tr.status in ("finished", "diverged")
