"""Input signals with exact derivatives, and piecewise-constant parameter schedules.

Signals are evaluated for a whole batch at once: ``SteeringBank`` turns B × nU
``Steering`` signals, of any mix of kinds, into arrays with a leading batch axis, so a
step costs the same few NumPy calls for B = 1 and B = 256.

Steering kinds (each with its exact derivative, which the simulator needs for
``dY1/dt``, docs/model.md §2):

* ``"sines"``: offset + Σ_k A_k sin(ω_k t + p_k), the paper's signal.
* ``"lane_change"``: an ISO-3888-1-style double lane change. From ``start`` on, one full
  sine period of steering A1 sin(2πτ/T1) over the lane change (τ = t − start), none
  while the car runs in the side lane for Th, then −A2 sin(2π(τ − T1 − Th)/T2) back,
  with ``durations = (T1, Th, T2)``. The angle is continuous; its rate jumps at the
  ends of the two sine periods (one-sided there: segments are [a, b)).
* ``"chirp"``: A sin φ(t), a sweep of the frequency f from f0 to f1 [Hz] over
  ``sweep_time`` from ``start`` on, linear (f = f0 + (f1 − f0) τ/T) or logarithmic
  (f = f0 (f1/f0)^(τ/T)); φ = 2π ∫ f dτ in closed form, dδ/dt = 2π f A cos φ. Zero
  before ``start``; after the sweep it keeps going at f1 with a continuous phase.
* ``"table"``: piecewise-linear through ``points`` = ((t, δ), ...), held constant
  before the first and after the last point; the rate is the slope of the segment
  [t_k, t_k+1) that holds t (right-continuous), 0 outside.

``offset`` is added to every kind (it is also the dashboard's manual steering).

A steering edit mid-run (``SteeringBank.edited_from``) reaches the plant over a ramp of
``ramp`` seconds: from the edit at t_e, U(t) = U_new(t) + ΔU h(τ) + ΔU' g(τ), τ = t − t_e,
where ΔU and ΔU' are the old signal's value and rate minus the new one's at t_e, and
h, g are the cubic Hermite basis on [0, T] (h(0) = 1, g'(0) = 1, the other ends and
slopes 0). So U and dU/dt are continuous at both ends of the ramp (U is C¹: the
measurement Y2 contains dY1/dt, which a step of U would make a Dirac), and from t_e + T
on U is the new signal exactly. An edit during a ramp starts a new one from the value
and rate of the moment, so a slider drag of many edits stays C¹ too.
"""

from __future__ import annotations

import copy
import dataclasses
from typing import Literal

import numpy as np

from . import records as rec

Array = np.ndarray
Kind = Literal["sines", "lane_change", "chirp", "table"]

# which fields each kind reads; any other field must keep its default
_USES = {
    "sines": {"amplitude", "omega", "phase"},
    "lane_change": {"amplitude", "start", "durations"},
    "chirp": {"amplitude", "start", "f0", "f1", "sweep_time", "sweep"},
    "table": {"points"},
}
_SHARED = {"kind", "offset"}


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class Steering:
    """One axle's steering angle δ(t) [rad] and its exact rate (see the module doc).

    ``kind = "sines"`` is the paper's signal (δ1 = 0.05 sin 2t + 0.01 sin 4t); no
    sines gives a constant angle. Fields a kind does not read must stay at their
    defaults (a stray ``f0`` on a sine signal is an error, not silently ignored).
    """

    kind: Kind = "sines"
    amplitude: tuple[float, ...] = ()  # [rad]; sines: one per sine; lane_change: (A,) or (A1, A2); chirp: (A,)
    omega: tuple[float, ...] = ()  # sines [rad/s]
    phase: tuple[float, ...] = ()  # sines [rad]; missing entries are 0
    offset: float = 0.0  # [rad], every kind; also the dashboard's manual steering
    start: float = 0.0  # lane_change, chirp: start time [s]
    durations: tuple[float, ...] = (1.5, 1.25, 1.25)  # lane_change: (T1 change, Th side lane, T2 back) [s]
    f0: float = 0.2  # chirp: start frequency [Hz]
    f1: float = 3.0  # chirp: end frequency [Hz]
    sweep_time: float = 10.0  # chirp: time to sweep from f0 to f1 [s]
    sweep: Literal["linear", "log"] = "linear"  # chirp
    points: tuple[tuple[float, float], ...] = ()  # table: (t [s], δ [rad]), times increasing

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if f.name not in _USES[self.kind] | _SHARED and value != f.default:
                used = ", ".join(sorted(_USES[self.kind] | {"offset"}))
                raise ValueError(f"{f.name} is not used by kind {self.kind!r} (it reads {used})")
            if f.name not in ("kind", "sweep") and not np.all(np.isfinite(np.asarray(value, dtype=float))):
                raise ValueError(f"{f.name} must be finite")
        getattr(self, f"_check_{self.kind}")()

    def _check_sines(self) -> None:
        if len(self.omega) != len(self.amplitude):
            raise ValueError(f"omega has {len(self.omega)} entries, amplitude has {len(self.amplitude)}")
        if len(self.phase) > len(self.amplitude):
            raise ValueError("phase has more entries than amplitude")

    def _check_lane_change(self) -> None:
        if len(self.amplitude) not in (1, 2):
            raise ValueError(f"lane_change: amplitude needs 1 or 2 entries (A1, A2), got {len(self.amplitude)}")
        if len(self.durations) != 3 or self.durations[0] <= 0 or self.durations[2] <= 0 or self.durations[1] < 0:
            raise ValueError(f"lane_change: durations must be (T1 > 0, Th ≥ 0, T2 > 0) [s], got {list(self.durations)}")

    def _check_chirp(self) -> None:
        if len(self.amplitude) != 1:
            raise ValueError(f"chirp: amplitude needs 1 entry, got {len(self.amplitude)}")
        if self.f0 <= 0 or self.f1 <= 0:
            raise ValueError(f"chirp: f0 and f1 must be > 0 Hz, got {self.f0:g}, {self.f1:g}")
        if self.sweep_time <= 0:
            raise ValueError(f"chirp: sweep_time must be > 0 s, got {self.sweep_time:g}")

    def _check_table(self) -> None:
        if not self.points:
            raise ValueError("table: points needs at least one (t, δ) pair")
        times = [t for t, _ in self.points]
        if any(b <= a for a, b in zip(times, times[1:])):
            raise ValueError("table: the times of points must increase")

    def __call__(self, t: float) -> tuple[float, float]:
        """δ(t) and dδ/dt of this one signal (a convenience; simulations use the bank)."""
        U, rate = SteeringBank([(self,)])(t)
        return float(U[0, 0]), float(rate[0, 0])


class SteeringBank:
    """B members × nU axles of ``Steering``, evaluated together: U(t), dU/dt (B, nU).

    Each kind present in the bank is evaluated for the whole (B, nU) block with its
    parameters set to zero where another kind applies, so mixing kinds costs one set
    of NumPy calls per kind. A bank of sines only runs exactly the arithmetic it always
    has (bit-identical results)."""

    def __init__(self, members: list[tuple[Steering, ...]], ramp: Array | float = 0.0) -> None:
        B, nU = len(members), len(members[0])
        self.members = tuple(tuple(m) for m in members)
        self.ramp = np.broadcast_to(np.asarray(ramp, dtype=float), (B,)).copy()  # [s] per member, for edits
        self.blend: Array | None = None  # (B, nU, 4): t_e, T, ΔU, ΔU' of the ramp in progress (edited_from)
        flat = [s for m in members for s in m]
        self.kinds = {s.kind for s in flat}
        K = max([len(s.amplitude) for s in flat if s.kind == "sines"] + [0])
        self.A = np.zeros((B, nU, K))
        self.w = np.zeros((B, nU, K))
        self.p = np.zeros((B, nU, K))
        self.c = np.zeros((B, nU))
        for b, m in enumerate(members):
            for i, s in enumerate(m):
                self.c[b, i] = s.offset
                if s.kind == "sines":
                    k = len(s.amplitude)
                    self.A[b, i, :k] = s.amplitude
                    self.w[b, i, :k] = s.omega
                    self.p[b, i, : len(s.phase)] = s.phase
        # value and rate in one sin call: A sin(ωt + p) and Aω sin(ωt + p + π/2)
        self._w2 = np.stack([self.w, self.w], axis=-2)  # (B, nU, 2, K)
        self._p2 = np.stack([self.p, self.p + np.pi / 2], axis=-2)
        self._A2 = np.stack([self.A, self.A * self.w], axis=-2)
        self._c2 = np.stack([self.c, np.zeros_like(self.c)], axis=-1)
        # the other kinds present, each evaluated (and packed) by a part of its own
        self._parts = {kind: part(members) for kind, part in _PARTS.items() if kind in self.kinds}
        self._extra = list(self._parts.values())

    def __call__(self, t: float) -> tuple[Array, Array]:
        U, rate = self._signal(t)
        if self.blend is not None:
            dU, drate = _ramp(self.blend, t)
            U, rate = U + dU, rate + drate
        return U, rate

    def _signal(self, t: float) -> tuple[Array, Array]:
        both = (self._A2 * np.sin(self._w2 * t + self._p2)).sum(axis=-1) + self._c2  # (B, nU, 2)
        U, rate = both[..., 0], both[..., 1]
        for part in self._extra:
            dU, drate = part(t)
            U, rate = U + dU, rate + drate
        return U, rate

    def record(self) -> rec.Steering:
        """This bank as the compiled engine takes it (``records.Steering``): the sines, each
        other kind's part (a blank one where the kind is absent), the ramp of an edit."""
        f = rec.floats
        B, nU = self.c.shape
        sines = rec.Sines(
            A=f(self._A2[..., 0, :]),
            Aw=f(self._A2[..., 1, :]),
            w=f(self._w2[..., 0, :]),
            p=f(self._p2[..., 0, :]),
            p_rate=f(self._p2[..., 1, :]),
            c=f(self._c2[..., 0]),
        )
        parts = {
            kind: self._parts[kind].record() if kind in self._parts else part.blank(B, nU)
            for kind, part in _PARTS.items()
        }
        blend = np.zeros((B, nU, 4)) if self.blend is None else self.blend
        ramp = rec.Ramp(*(f(blend[..., q]) for q in range(4)))  # t_e, T, ΔU, ΔU' (edited_from)
        return rec.Steering(sines, parts["lane_change"], parts["chirp"], parts["table"], ramp)

    def edited_from(self, before: SteeringBank, t: float) -> SteeringBank:
        """The inputs when this bank's signals replace ``before``'s at time ``t`` (a
        steering edit): ``before`` itself when the signals and ramps are the same (a ramp
        in progress goes on), else this bank with a ramp from ``before``'s value and rate
        at ``t`` to its own signal, over each member's ``ramp`` seconds (module doc).
        A member whose ramp is 0 gets the new signal at once."""
        if self.members == before.members and np.array_equal(self.ramp, before.ramp):
            return before
        if not self.ramp.any() or self.c.shape != before.c.shape:
            return self
        (U0, r0), (U1, r1) = before(t), self._signal(t)
        out = copy.copy(self)
        T = np.broadcast_to(self.ramp[:, None], U1.shape)
        out.blend = np.stack([np.full(U1.shape, float(t)), T, U0 - U1, r0 - r1], axis=-1)
        return out


def _ramp(blend: Array, t: float) -> tuple[Array, Array]:
    """The ramp's correction to U and dU/dt at t: ΔU h + ΔU' g (module doc), 0 outside
    [t_e, t_e + T) and where T = 0."""
    t0, T, dU, dr = blend[..., 0], blend[..., 1], blend[..., 2], blend[..., 3]
    tau = t - t0
    on = (T > 0) & (tau >= 0) & (tau < T)
    Ts = np.where(on, T, 1.0)
    x = np.where(on, tau / Ts, 0.0)
    om = 1.0 - x
    U = dU * om * om * (1.0 + 2.0 * x) + dr * Ts * x * om * om
    rate = -6.0 * dU * x * om / Ts + dr * om * (1.0 - 3.0 * x)
    return np.where(on, U, 0.0), np.where(on, rate, 0.0)


def _params(members: list[tuple[Steering, ...]], kind: str, get, n: int, fill: float = 0.0) -> Array:
    """(B, nU, n) parameters of the members of ``kind`` (``fill`` elsewhere)."""
    B, nU = len(members), len(members[0])
    out = np.full((B, nU, n), fill)
    for b, m in enumerate(members):
        for i, s in enumerate(m):
            if s.kind == kind:
                out[b, i] = get(s)
    return out


class _LaneChanges:
    def __init__(self, members) -> None:
        amp = _params(members, "lane_change", lambda s: (s.amplitude * 2)[:2], 2)
        dur = _params(members, "lane_change", lambda s: s.durations, 3, fill=1.0)
        self.A1, self.A2 = amp[..., 0], amp[..., 1]
        self.t0 = _params(members, "lane_change", lambda s: (s.start,), 1)[..., 0]
        self.T1, self.Th, self.T2 = dur[..., 0], dur[..., 1], dur[..., 2]
        self.w1, self.w2 = 2 * np.pi / self.T1, 2 * np.pi / self.T2

    def record(self) -> rec.LaneChanges:
        f = rec.floats
        return rec.LaneChanges(
            True, f(self.A1), f(self.A2), f(self.t0), f(self.T1), f(self.Th), f(self.T2), f(self.w1), f(self.w2)
        )

    @staticmethod
    def blank(B: int, nU: int) -> rec.LaneChanges:
        """The record of a bank without lane changes (not read)."""
        return rec.LaneChanges(False, *(np.zeros((B, nU)) for _ in range(8)))

    def __call__(self, t: float) -> tuple[Array, Array]:
        tau = t - self.t0
        on1 = (tau >= 0) & (tau < self.T1)
        tau2 = tau - self.T1 - self.Th
        on2 = (tau2 >= 0) & (tau2 < self.T2)
        s1, s2 = self.w1 * tau, self.w2 * tau2
        U = np.where(on1, self.A1 * np.sin(s1), 0.0) - np.where(on2, self.A2 * np.sin(s2), 0.0)
        rate = np.where(on1, self.A1 * self.w1 * np.cos(s1), 0.0) - np.where(on2, self.A2 * self.w2 * np.cos(s2), 0.0)
        return U, rate


class _Chirps:
    def __init__(self, members) -> None:
        g = lambda name: _params(members, "chirp", lambda s: (getattr(s, name),), 1, fill=1.0)[..., 0]  # noqa: E731
        self.A = _params(members, "chirp", lambda s: s.amplitude, 1)[..., 0]
        self.t0, self.f0, self.f1, self.T = g("start"), g("f0"), g("f1"), g("sweep_time")
        self.log = _params(members, "chirp", lambda s: (float(s.sweep == "log" and s.f1 != s.f0),), 1)[..., 0] > 0
        self.k = (self.f1 - self.f0) / self.T  # linear rate [Hz/s]
        ln_r = np.where(self.log, np.log(self.f1 / self.f0), 1.0)
        self.c = self.T / ln_r  # log: f = f0 exp(τ/c)
        self.phi_end = self._phase(self.T)

    def record(self) -> rec.Chirps:
        f = rec.floats
        return rec.Chirps(
            True,
            f(self.A),
            f(self.t0),
            f(self.f0),
            f(self.f1),
            f(self.T),
            np.array(self.log, dtype=np.bool_, order="C"),
            f(self.k),
            f(self.c),
            f(self.phi_end),
        )

    @staticmethod
    def blank(B: int, nU: int) -> rec.Chirps:
        """The record of a bank without chirps (not read)."""
        z = [np.zeros((B, nU)) for _ in range(8)]
        return rec.Chirps(False, *z[:5], np.zeros((B, nU), dtype=np.bool_), *z[5:])

    def _phase(self, tau: Array | float) -> Array:
        linear = self.f0 * tau + 0.5 * self.k * tau**2
        logs = self.f0 * self.c * np.expm1(np.where(self.log, tau / self.c, 0.0))
        return 2 * np.pi * np.where(self.log, logs, linear)

    def __call__(self, t: float) -> tuple[Array, Array]:
        tau = t - self.t0
        inside = np.clip(tau, 0.0, self.T)
        f = np.where(self.log, self.f0 * np.exp(np.where(self.log, inside / self.c, 0.0)), self.f0 + self.k * inside)
        phi = np.where(tau <= self.T, self._phase(inside), self.phi_end + 2 * np.pi * self.f1 * (tau - self.T))
        started = tau >= 0
        U = np.where(started, self.A * np.sin(phi), 0.0)
        rate = np.where(started, 2 * np.pi * f * self.A * np.cos(phi), 0.0)
        return U, rate


class _Tables:
    def __init__(self, members) -> None:
        M = max(len(s.points) for m in members for s in m if s.kind == "table") + 1
        B, nU = len(members), len(members[0])
        self.T = np.tile(np.arange(M, dtype=float), (B, nU, 1))  # knots; unused rows stay 0 valued
        self.V = np.zeros((B, nU, M))
        for b, m in enumerate(members):
            for i, s in enumerate(m):
                if s.kind == "table":
                    n = len(s.points)
                    ts, vs = np.array(s.points, dtype=float).T
                    # padding: flat segments after the last point, one second apart
                    self.T[b, i] = np.concatenate([ts, ts[-1] + np.arange(1, M - n + 1)])
                    self.V[b, i] = np.concatenate([vs, np.full(M - n, vs[-1])])
        self.slope = np.diff(self.V, axis=-1) / np.diff(self.T, axis=-1)  # (B, nU, M−1)

    def record(self) -> rec.Tables:
        return rec.Tables(True, rec.floats(self.T), rec.floats(self.V), rec.floats(self.slope))

    @staticmethod
    def blank(B: int, nU: int) -> rec.Tables:
        """The record of a bank without tables (not read)."""
        return rec.Tables(False, np.zeros((B, nU, 2)), np.zeros((B, nU, 2)), np.zeros((B, nU, 1)))

    def __call__(self, t: float) -> tuple[Array, Array]:
        k = (self.T <= t).sum(axis=-1) - 1  # segment [T_k, T_k+1) holding t
        before, after = k < 0, k >= self.T.shape[-1] - 1
        j = np.clip(k, 0, self.T.shape[-1] - 2)[..., None]
        T0 = np.take_along_axis(self.T, j, -1)[..., 0]
        V0 = np.take_along_axis(self.V, j, -1)[..., 0]
        slope = np.take_along_axis(self.slope, j, -1)[..., 0]
        U = np.where(before, self.V[..., 0], np.where(after, self.V[..., -1], V0 + slope * (t - T0)))
        rate = np.where(before | after, 0.0, slope)
        return U, rate


# the kinds that are not sines, each with the part that evaluates it, in this order
_PARTS = {"lane_change": _LaneChanges, "chirp": _Chirps, "table": _Tables}


class Schedule:
    """Right-continuous piecewise-constant values for a batch: at(t) → (B, n).

    Built from per-member, per-component lists of (t_start, value); the first entry
    of each list must start at t = 0.
    """

    def __init__(self, members: list[tuple[tuple[tuple[float, float], ...], ...]]) -> None:
        times = sorted({t for m in members for comp in m for t, _ in comp})
        self.times = np.array(times)
        self.values = np.array([[[_value_at(comp, t) for comp in m] for t in times] for m in members])
        self._rows = [self.values[:, k] for k in range(len(times))]  # the same object while θ holds

    def record(self) -> rec.Schedule:
        """The schedule as the compiled engine takes it (``records.Schedule``)."""
        return rec.Schedule(rec.floats(self.times), rec.floats(self.values))

    def at(self, t: float) -> Array:
        k = int(np.searchsorted(self.times, t, side="right")) - 1
        return self._rows[max(k, 0)]


def _value_at(comp: tuple[tuple[float, float], ...], t: float) -> float:
    value = comp[0][1]
    for t0, v in comp:
        if t0 <= t:
            value = v
    return value
