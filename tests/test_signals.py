"""Steering signals: exact rates, batch evaluation, the paper's sines unchanged, TOML."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rollobs_app.core.signals import Steering, SteeringBank
from rollobs_app.scenario import ScenarioError, loads

pytestmark = pytest.mark.unit

PAPER = Steering(amplitude=(0.05, 0.01), omega=(2.0, 4.0))
LANE = Steering(kind="lane_change", amplitude=(0.06, 0.085), start=0.5, durations=(1.5, 1.25, 1.25))
CHIRP_LIN = Steering(kind="chirp", amplitude=(0.03,), f0=0.2, f1=3.0, sweep_time=10.0, start=0.3)
CHIRP_LOG = Steering(kind="chirp", amplitude=(0.02,), f0=0.2, f1=3.0, sweep_time=8.0, sweep="log", offset=0.001)
TABLE = Steering(kind="table", points=((0.5, 0.0), (1.0, 0.02), (2.0, -0.01), (2.5, -0.01), (3.0, 0.0)))
ALL = [PAPER, LANE, CHIRP_LIN, CHIRP_LOG, TABLE]


def kinks(s: Steering) -> list[float]:
    """Times where the rate may jump (the rate is one-sided there)."""
    if s.kind == "lane_change":
        T1, Th, T2 = s.durations
        return [s.start, s.start + T1, s.start + T1 + Th, s.start + T1 + Th + T2]
    if s.kind == "chirp":
        return [s.start, s.start + s.sweep_time]
    if s.kind == "table":
        return [t for t, _ in s.points]
    return []


def reference_sines(s: Steering, t: float) -> tuple[float, float]:
    """The paper's signal in closed form."""
    ph = list(s.phase) + [0.0] * (len(s.amplitude) - len(s.phase))
    u = s.offset + sum(a * math.sin(w * t + p) for a, w, p in zip(s.amplitude, s.omega, ph))
    du = sum(a * w * math.cos(w * t + p) for a, w, p in zip(s.amplitude, s.omega, ph))
    return u, du


def test_sines_bank_is_bit_identical_to_the_original_arithmetic():
    """The bank's sine path is the one it always had: A sin(ωt + p) and Aω sin(ωt + p + π/2)
    summed over k, plus the offset, with nothing added for other kinds."""
    bank = SteeringBank([(PAPER, Steering(offset=0.01))])
    A = np.array([[[0.05, 0.01], [0.0, 0.0]]])
    w = np.array([[[2.0, 4.0], [0.0, 0.0]]])
    p = np.zeros_like(A)
    c = np.array([[0.0, 0.01]])
    for t in np.linspace(0.0, 10.0, 1001):
        both = (np.stack([A, A * w], -2) * np.sin(np.stack([w, w], -2) * t + np.stack([p, p + np.pi / 2], -2))).sum(
            -1
        ) + np.stack([c, np.zeros_like(c)], -1)
        U, rate = bank(t)
        assert U.tobytes() == both[..., 0].tobytes() and rate.tobytes() == both[..., 1].tobytes()
        u_ref, du_ref = reference_sines(PAPER, t)
        assert U[0, 0] == pytest.approx(u_ref, abs=1e-15) and rate[0, 0] == pytest.approx(du_ref, abs=1e-14)


@pytest.mark.parametrize("sig", ALL, ids=lambda s: s.kind + ("_log" if s.sweep == "log" else ""))
@settings(max_examples=60, deadline=None)
@given(t=st.floats(0.0, 12.0))
def test_rate_is_the_derivative(sig, t):
    """The rate matches a central difference of the value wherever the signal is smooth."""
    h = 1e-6
    if any(abs(t - k) < 10 * h for k in kinks(sig)):
        return
    u_p, _ = sig(t + h)
    u_m, _ = sig(t - h)
    _, rate = sig(t)
    scale = 1.0 + abs(rate)
    assert (u_p - u_m) / (2 * h) == pytest.approx(rate, abs=2e-6 * scale)


def test_lane_change_shape():
    A1, A2 = LANE.amplitude
    T1, Th, T2 = LANE.durations
    t0 = LANE.start
    assert LANE(t0 - 0.1) == (0.0, 0.0)
    assert LANE(t0 + T1 / 4)[0] == pytest.approx(A1)  # peak of the first sine period
    assert LANE(t0 + T1 + Th / 2) == (0.0, 0.0)  # straight in the side lane
    assert LANE(t0 + T1 + Th + T2 / 4)[0] == pytest.approx(-A2)  # steering back
    assert LANE(t0 + T1 + Th + T2 + 0.1) == (0.0, 0.0)
    # continuous at every segment end, and a full period: no net heading change from each part
    for k in kinks(LANE):
        assert abs(LANE(k - 1e-9)[0] - LANE(k + 1e-9)[0]) < 1e-9
    ts = np.linspace(t0, t0 + T1, 20001)
    assert abs(np.trapezoid([LANE(t)[0] for t in ts], ts)) < 1e-9
    # one amplitude means the same for both lane changes
    single = Steering(kind="lane_change", amplitude=(0.04,), durations=(1.0, 0.5, 1.0))
    assert single(0.25)[0] == pytest.approx(0.04) and single(1.75)[0] == pytest.approx(-0.04)


@pytest.mark.parametrize("sig", [CHIRP_LIN, CHIRP_LOG], ids=["linear", "log"])
def test_chirp_frequency_sweeps_from_f0_to_f1(sig):
    """The instantaneous frequency dφ/dt / 2π, from the phase of value and rate, runs from
    f0 to f1 along the law, and stays at f1 after the sweep."""
    A = sig.amplitude[0]

    def freq(t):
        u, du = sig(t)
        u -= sig.offset
        # u = A sin φ, du = 2π f A cos φ  ⇒  f = |du| / (2π sqrt(A² − u²)) away from the peaks
        return abs(du) / (2 * np.pi * math.sqrt(max(A * A - u * u, 1e-30)))

    T = sig.sweep_time
    for frac in (0.0, 0.25, 0.5, 0.75, 1.0):
        tau = frac * T
        expected = sig.f0 + (sig.f1 - sig.f0) * frac if sig.sweep == "linear" else sig.f0 * (sig.f1 / sig.f0) ** frac
        t = sig.start + tau
        u, _ = sig(t)
        if abs(u - sig.offset) > 0.95 * A:  # near a peak the formula is ill-conditioned
            t += 0.01
            tau += 0.01
            expected = (
                sig.f0 + (sig.f1 - sig.f0) * min(tau / T, 1)
                if sig.sweep == "linear"
                else sig.f0 * (sig.f1 / sig.f0) ** min(tau / T, 1)
            )
        assert freq(t) == pytest.approx(expected, rel=2e-3)
    assert freq(sig.start + T + 0.37) == pytest.approx(sig.f1, rel=1e-6)
    assert sig(sig.start - 0.1) == (sig.offset, 0.0)
    # the phase is continuous at the end of the sweep
    end = sig.start + T
    assert abs(sig(end - 1e-9)[0] - sig(end + 1e-9)[0]) < 1e-6


def test_table_interpolates_and_holds():
    assert TABLE(0.0) == (0.0, 0.0)
    assert TABLE(0.75) == pytest.approx((0.01, 0.04))
    assert TABLE(1.0) == pytest.approx((0.02, -0.03))  # a knot starts its segment
    assert TABLE(1.5) == pytest.approx((0.005, -0.03))
    assert TABLE(2.25) == pytest.approx((-0.01, 0.0))
    assert TABLE(3.0) == (0.0, 0.0)
    assert TABLE(9.0) == (0.0, 0.0)
    one = Steering(kind="table", points=((1.0, 0.03),), offset=0.01)
    assert one(0.0) == pytest.approx((0.04, 0.0)) and one(5.0) == pytest.approx((0.04, 0.0))


def test_mixed_bank_equals_members_one_by_one():
    """A bank mixing every kind over members and axles gives each member's own signal."""
    members = [(PAPER, LANE), (CHIRP_LOG, TABLE), (TABLE, Steering()), (CHIRP_LIN, PAPER)]
    bank = SteeringBank(members)
    for t in np.linspace(0.0, 11.0, 257):
        U, rate = bank(t)
        assert U.shape == rate.shape == (4, 2)
        for b, pair in enumerate(members):
            for i, s in enumerate(pair):
                u, du = s(t)
                assert U[b, i] == pytest.approx(u, abs=1e-15) and rate[b, i] == pytest.approx(du, abs=1e-13)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(kind="sines", amplitude=(0.1,), omega=(1.0,), f0=1.0), "f0 is not used by kind 'sines'"),
        (dict(kind="lane_change", amplitude=(0.1, 0.1, 0.1)), "amplitude needs 1 or 2"),
        (dict(kind="lane_change", amplitude=(0.1,), durations=(1.0, 1.0)), "durations must be"),
        (dict(kind="chirp", amplitude=(0.1,), f0=0.0), "f0 and f1 must be > 0"),
        (dict(kind="chirp", amplitude=(0.1,), omega=(1.0,)), "omega is not used by kind 'chirp'"),
        (dict(kind="table", points=((0.0, 0.0), (0.0, 1.0))), "times of points must increase"),
        (dict(kind="table"), "at least one"),
        (dict(kind="table", points=((0.0, float("nan")),)), "points must be finite"),
    ],
)
def test_invalid_signals_are_refused(kwargs, message):
    with pytest.raises(ValueError, match=message):
        Steering(**kwargs)


def test_toml_round_trip_and_errors_name_the_key():
    text = """
[steering.front]
kind = "chirp"
amplitude = [0.03]
f0 = 0.2
f1 = 3.0
sweep = "log"
[steering.rear]
kind = "table"
points = [[0.0, 0.0], [1.0, 0.01]]
"""
    sc = loads(text)
    assert sc.steering.front == Steering(kind="chirp", amplitude=(0.03,), f0=0.2, f1=3.0, sweep="log")
    assert sc.steering.rear.points == ((0.0, 0.0), (1.0, 0.01))
    assert loads(sc.dumps()) == sc
    with pytest.raises(ScenarioError) as e:
        loads('[steering.front]\nkind = "lane_change"\namplitude = [0.1]\nf1 = 2.0\n', source="x.toml")
    assert str(e.value).startswith("x.toml: steering.front: f1 is not used by kind 'lane_change'")
    assert "\n" not in str(e.value)
    with pytest.raises(ScenarioError, match="steering.front.kind: must be one of"):
        loads('[steering.front]\nkind = "square"\n')


# --- steering edits ramp (SteeringBank.edited_from) ------------------------------------------
def _bank(front: Steering, ramp: float = 0.2) -> SteeringBank:
    return SteeringBank([(front, Steering())], ramp=ramp)


def test_a_steering_edit_ramps_from_the_old_signal_onto_the_new_one_c1():
    """At the edit the plant keeps the old value and rate; from t_e + T on it has the new
    signal exactly; in between the rate is the derivative of the angle. U is C¹ at the
    ramp's end: the distance to the new signal shrinks as ε² (measured order 2)."""
    old, new = _bank(PAPER), _bank(Steering(amplitude=(0.02,), omega=(3.0,), offset=0.05))
    te, T = 1.234, 0.2
    ramp = new.edited_from(old, te)
    assert ramp is not new and new.blend is None
    for a, b in zip(ramp(te), old(te)):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-15)
    for a, b in zip(ramp(te + T), new(te + T)):  # (te + T) − te may round to just under T
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-15)
    for t in (te + T + 1e-9, te + 3.0):
        for a, b in zip(ramp(t), new(t)):
            assert a.tobytes() == b.tobytes()
    h = 1e-6
    for t in np.linspace(te + 1e-4, te + T - 1e-4, 37):
        du = (ramp(t + h)[0] - ramp(t - h)[0]) / (2 * h)
        np.testing.assert_allclose(ramp(t)[1], du, rtol=0, atol=1e-8)
    gaps = []
    for eps in (1e-2, 5e-3, 2.5e-3):
        gaps.append(abs(ramp(te + T - eps)[0][0, 0] - new(te + T - eps)[0][0, 0]))
    for a, b in zip(gaps, gaps[1:]):
        assert 3.7 < a / b < 4.3, gaps
    # the rate is continuous at both ends
    assert abs(ramp(te + T - 1e-7)[1][0, 0] - new(te + T)[1][0, 0]) < 1e-5
    assert abs(ramp(te + 1e-7)[1][0, 0] - old(te)[1][0, 0]) < 1e-5


def test_an_edit_during_a_ramp_starts_from_the_moment_and_equal_signals_keep_it():
    """A slider drag: a second edit mid-ramp keeps U and its rate continuous. A retune
    that leaves the steering as it is (a gain edit) keeps the ramp in progress. Ramp 0
    is a step, as before ramps existed."""
    a, b, c = _bank(PAPER), _bank(Steering(offset=0.05)), _bank(Steering(offset=-0.02))
    first = b.edited_from(a, 1.0)
    second = c.edited_from(first, 1.05)
    for x, y in zip(second(1.05), first(1.05)):
        np.testing.assert_allclose(x, y, rtol=0, atol=1e-15)
    for x, y in zip(second(1.2501), c(1.2501)):
        assert x.tobytes() == y.tobytes()
    assert _bank(Steering(offset=0.05)).edited_from(first, 1.1) is first
    step = _bank(Steering(offset=0.05), ramp=0.0).edited_from(_bank(PAPER, ramp=0.0), 1.0)
    assert step.blend is None and step(1.0)[0][0, 0] == 0.05


def test_the_ramp_is_per_member_and_a_member_without_change_keeps_its_signal_bit_for_bit():
    before = SteeringBank([(PAPER, Steering()), (PAPER, Steering())], ramp=[0.2, 0.0])
    after = SteeringBank([(Steering(offset=0.05), Steering()), (Steering(offset=0.05), Steering())], ramp=[0.2, 0.0])
    ramp = after.edited_from(before, 2.0)
    U, _ = ramp(2.1)
    assert 0 < U[0, 0] < 0.05 and U[1, 0] == 0.05  # member 1 steps
    same = SteeringBank([(PAPER, Steering()), (Steering(offset=0.05), Steering())], ramp=0.2)
    U, rate = same.edited_from(SteeringBank([(PAPER, Steering()), (PAPER, Steering())], ramp=0.2), 2.0)(2.1)
    U0, r0 = _bank(PAPER)(2.1)
    assert U[0].tobytes() == U0[0].tobytes() and rate[0].tobytes() == r0[0].tobytes()


@pytest.mark.parametrize("bad, why", [(-0.1, "must be ≥ 0"), (11.0, "must be ≤ 10")])
def test_a_bad_ramp_is_one_line_naming_the_key(bad, why):
    with pytest.raises(ScenarioError) as e:
        loads(f"[steering]\nramp = {bad}\n", source="x.toml")
    assert "steering.ramp" in str(e.value) and why in str(e.value) and "\n" not in str(e.value)
