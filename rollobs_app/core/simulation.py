"""Stepping the plant, the measurements, the estimator and the observer together.

The four form a cascade within each step: the plant (eq:originalSystems) gives the
boundary measurements (eq:Y1, eq:Y2), which drive the estimator (Theorem 3.1),
whose θ̂ and the measurements drive the adaptive observer (eq:observer). Their
right-hand sides are in ``observer``, the schemes' pieces in ``stepping``.

* scheme "characteristics" (order 2): the patches by the exact transport of
  ``transport.Characteristics``, their end coefficients from an Euler predictor; the
  lumped states by the trapezoidal rule with the tyre forces integrated by an
  exponentially fitted rule (exact for the patches' relaxation); the estimator and
  observer by the trapezoidal rule, A-stable for any gain (their right-hand sides
  are linear in their own states, the inputs known at both ends of the step). Steps
  are subdivided where the predictor's local error estimate asks for it.
* scheme "upwind" (order 1): the paper's discretisation, explicit Euler throughout.

``Simulation`` owns the state and knows nothing of files, viser or Rerun. Every array
carries a leading batch axis B; a batch steps B variations of one problem together.
"""

from __future__ import annotations

import copy
import dataclasses

import numpy as np

from . import compiled
from . import observer as ob
from . import plant as pt
from . import records as rec
from .estimator import Estimator, EstimatorState
from .outputs import Outputs
from .problem import Problem
from .signals import SteeringBank
from .stepping import VarthetaMatrices, fitted_integral, largest_power_of_two_dividing, pick, substep_counts
from .system import mv

Array = np.ndarray


def _drive(K1z: Array, rest: Array | None) -> Array:
    """The series ``K1z``: the whole force G1 multiplies, 𝒦1[z] + Θ Σ(v) 𝒦2[z] + h1(v)
    (the vehicle's tyre forces, the LuGre wheel's F); 𝒦1[z] where there is no K3, h1."""
    return K1z if rest is None else K1z + rest


def _batched(x, B: int, tail: tuple[int, ...]) -> Array:
    """``x`` broadcast to (B, *tail), as a fresh float array."""
    return np.broadcast_to(np.asarray(x, dtype=float), (B,) + tail).copy()


class Simulation:
    """One writer of the state. ``step()`` advances Δt; ``raw()`` reads the state,
    ``derive()`` the outputs from it, ``sample()`` both."""

    # what one step changes: a batch whose members take different substeps advances
    # each group from the same start and picks every member's end from its own group
    _STEP_STATE = ("X", "z", "est", "z_hat", "X_hat", "pose", "_gram", "_start", "_pose_rate", "_err", "sensor")

    def __init__(self, problem: Problem, engine: str | None = None, report=None) -> None:
        sys_ = problem.system
        self.B = problem.batch
        self.problem = problem
        self._setup(problem)
        B, nX, nz = self.B, sys_.nX, sys_.nz
        self.n = 0
        self.X = _batched(problem.X0, B, (nX,))
        self.X_hat = _batched(problem.X_hat0, B, (nX,))
        self.z = self.T.init(_batched(problem.z0, B, (nz,)))
        self.z_hat = self.T_hat.init(_batched(problem.z_hat0, B, (nz,)))
        self.est = self.estimator.initial(problem.theta_hat0)
        self.pose = np.zeros((B, 3))
        self.sensor = pt.Sensor.new(self._noise_std(problem), problem.sample_rate, problem.seeds)
        self.status, self.message = "running", ""
        W = max(1, round(problem.pe_window / problem.dt))
        self._gram = np.zeros((B, nz, nz))  # ∫₀ᵗ phi_f phi_fᵀ / (1 + |phi_f|²), for pe_level
        self._gram_ring = np.zeros((W + 1, B, nz, nz))  # its values at the last W steps
        self._start: dict | None = None  # the point at the step's start (see ``_begin``)
        self._pose_rate: Array | None = None
        self._err: Array | None = None  # local error estimate of each member's last substep
        self._k_last = np.ones(self.B, dtype=int)
        self.engine, self._compiled = "numpy", None
        self.use_engine(compiled.choose(problem.engine if engine is None else engine, problem), report)

    def use_engine(self, engine: str, report=None) -> None:
        """Step on "numpy" or "numba" from now on (at a step boundary; the state carries
        over exactly). ``report`` hears "compiling (first run only)…" if numba compiles.
        "numba" on a problem it cannot run (a retune gave the observer a model of its
        own, ``Problem.not_compiled``) stays on NumPy."""
        if engine == "numba" and self.problem.not_compiled():
            engine = "numpy"
        if engine == self.engine:
            return
        if engine == "numpy":
            self._compiled.unpack(self)
            self._compiled = None
        else:
            compiled.choose("numba", self.problem)
            self._compiled = compiled.Compiled(self, report)
        self.engine = engine

    # --- set-up ------------------------------------------------------------------
    def _noise_std(self, p: Problem) -> tuple[Array, Array]:
        nz = p.system.nz
        return _batched(p.noise_Y1, self.B, (nz,)), _batched(p.noise_Y2, self.B, (nz,))

    def _setup(self, p: Problem) -> None:
        sys_, obs = p.system, p.observed
        B, nX, nz = self.B, sys_.nX, sys_.nz
        self.h = p.dt
        self.T = p.transport(sys_.Lambda)
        self.T_hat = p.transport(p.lambda_hat, obs)
        self.L1 = _batched(p.L1, B, (nX, nz))
        # substeps follow the plant's local error; a log has no plant and its own sampling
        self.kmax = (
            largest_power_of_two_dividing(p.segments_per_step) if self.T.order == 2 and p.measured is None else 1
        )
        self.vartheta_matrices = VarthetaMatrices(sys_.A1, obs.A1 + self.L1 @ obs.A2, self.h, self.kmax, p.vartheta)
        self.estimator = Estimator(
            _batched(p.rho, B, (1,)), _batched(p.psi, B, (1,)), _batched(p.Gamma, B, (nz, nz)), p.vartheta
        )
        self.outputs = Outputs(self.T, self.T_hat, _batched(np.eye(nX) if p.P is None else p.P, B, (nX, nX)), p.gamma_V)

    def retune(self, problem: Problem) -> None:
        """Swap in new parameters at the current time, keeping the state. Profiles are
        carried to a changed grid by the grids' own interpolation. The time step and
        the pe_level window cannot change mid-run (``ValueError``): the scenario layer
        refuses such edits before they get here."""
        old = self.problem
        for name in ("dt", "pe_window", "seeds"):
            if getattr(problem, name) != getattr(old, name):
                raise ValueError(f"retune cannot change {name} mid-run; start a new Simulation")
        if isinstance(problem.inputs, SteeringBank) and isinstance(old.inputs, SteeringBank):
            # a steering edit ramps from the signal of the moment (signals.SteeringBank.edited_from)
            problem = dataclasses.replace(problem, inputs=problem.inputs.edited_from(old.inputs, self.t))
        engine = self.engine
        self.use_engine("numpy")
        old_T, old_T_hat = self.T, self.T_hat
        self.problem = problem
        self._setup(problem)
        for name, new, prev in (("z", self.T, old_T), ("z_hat", self.T_hat, old_T_hat)):
            move = new.onto(prev)
            if move is not None:
                setattr(self, name, move(getattr(self, name)))
        self.sensor.retune(self._noise_std(problem), problem.sample_rate)
        self._start = None
        self.use_engine(engine)

    @property
    def t(self) -> float:
        return self.n * self.h

    @property
    def substeps(self) -> Array:
        """The substeps each member took in the last step (a copy)."""
        return self._k_last.copy()

    # --- checkpoints ------------------------------------------------------------------
    def checkpoint(self) -> dict:
        """The state at this step boundary, to ``restore`` later: the step's state, the PE
        window's ring, the problem. Arrays are never changed in place but for the ring,
        which is copied. On the compiled engine the state is unpacked first (exactly, as
        for a switch of engine), and the engine steps on from its own copy."""
        if self._compiled is not None:
            self._compiled.unpack(self)
        state = {name: getattr(self, name) for name in self._STEP_STATE}
        return state | dict(
            sensor=copy.deepcopy(self.sensor),
            n=self.n,
            _gram_ring=self._gram_ring.copy(),
            _k_last=self._k_last,
            status=self.status,
            message=self.message,
            problem=self.problem,
        )

    def restore(self, cp: dict) -> None:
        """Back to a ``checkpoint`` of this run: stepping on from it gives what stepping
        on gave when it was taken, to the bit (on the compiled engine, the state is
        packed for it again)."""
        if cp["problem"] is not self.problem:
            self.problem = cp["problem"]
            self._setup(self.problem)
        for name, value in cp.items():
            if name not in ("problem", "sensor", "_gram_ring"):
                setattr(self, name, value)
        self.sensor = copy.deepcopy(cp["sensor"])  # the checkpoint's own stay as they were
        self._gram_ring = cp["_gram_ring"].copy()
        if self._compiled is not None:
            self._compiled = compiled.Compiled(self)

    # --- the compiled engine's records -------------------------------------------------
    def record(self) -> tuple[rec.State, rec.Start]:
        """The state and the step's start point as the compiled engine takes them
        (``records.State``, ``records.Start``): copies, but for the PE window's ring, which
        the kernels fill in place. On a log the plant's part of the start point is a
        placeholder the kernels keep as it is."""
        B, f = self.B, rec.floats
        s0 = self._begin()
        pl, ob_ = s0["plant"], s0["obs"]
        nX, nz = self.problem.system.nX, self.problem.system.nz
        if pl is None:
            pl = dict(
                a=np.zeros((B, nz)),
                b=np.zeros((B, nz)),
                C=np.zeros((B, nz, nz)),
                f=np.zeros((B, nX)),
                K1z=np.zeros((B, nz)),
            )
        rest = lambda d: np.zeros((B, nz)) if d.get("rest") is None else f(d["rest"])  # noqa: E731
        est, prate = self.est, self._pose_rate
        state = rec.State(
            X=f(self.X),
            X_hat=f(self.X_hat),
            z=f(self.z),
            z_hat=f(self.z_hat),
            filters=f(est.filters),
            RQ=f(est.RQ),
            theta_hat=f(est.theta_hat),
            P=f(est.P),
            p=f(est.p),
            pose=f(self.pose),
            gram=f(self._gram),
            ring=self._gram_ring,
            err=f(np.zeros(B) if self._err is None else self._err),
            k_last=np.array(self._k_last, dtype=np.int64),
            has_err=np.array([self._err is not None]),
        )
        start = rec.Start(
            theta=f(s0["theta"]),
            U=f(s0["U"]),
            a=f(pl["a"]),
            b=f(pl["b"]),
            C=f(pl["C"]),
            f=f(pl["f"]),
            K1z=f(pl["K1z"]),
            u=f(ob_["u"]),
            Z1=f(ob_["Z1"][:, 0]),
            Y1=f(ob_["Y1"]),
            Y2=f(ob_["Y2"]),
            a_hat=f(ob_["a_hat"]),
            C_hat=f(ob_["C"]),
            K1z_hat=f(ob_["K1z_hat"]),
            g_rest=f(ob_["g_rest"]),
            pose_rate=f(np.zeros((B, 3)) if prate is None else prate),
            has_pose_rate=np.full(B, prate is not None),
            rest=rest(pl),
            rest_hat=rest(ob_),
        )
        return state, start

    def take_back(self, state: rec.State, start: rec.Start) -> None:
        """The state the compiled engine leaves in its records (``record``'s), exactly."""
        s = rec.State(**{name: a if a is state.ring else a.copy() for name, a in zip(state._fields, state)})
        p = rec.Start(*(a.copy() for a in start))
        self.X, self.X_hat, self.z, self.z_hat, self.pose, self._gram = s.X, s.X_hat, s.z, s.z_hat, s.pose, s.gram
        self.est = EstimatorState(s.filters, s.RQ, s.theta_hat, s.P, s.p)
        self._err = s.err if s.has_err[0] else None
        self._k_last = s.k_last
        self._pose_rate = p.pose_rate if p.has_pose_rate.all() else None
        sys_ = self.problem.observed
        vm = sys_.h2_inv(p.Y1)
        has = sys_.has_rest
        plant = (
            None
            if self.problem.measured is not None
            else dict(v=None, S=None, a=p.a, b=p.b, C=p.C, K1z=p.K1z, rest=p.rest if has else None, f=p.f)
        )
        obs = dict(
            vm=vm,
            S=sys_.Sigma(vm),
            Z1=p.Z1[:, None],
            u=p.u,
            Y1=p.Y1,
            Y2=p.Y2,
            a_hat=p.a_hat,
            C=p.C_hat,
            K1z_hat=p.K1z_hat,
            g_rest=p.g_rest,
            rest=p.rest_hat if has else None,
        )
        self._start = dict(theta=self.problem.theta.at(self.t), U=p.U, plant=plant, obs=obs)

    # --- the point at a step's start ------------------------------------------------
    def _point(self, t: float, theta: Array, U: Array, U_rate: Array, measured: tuple | None) -> dict:
        sys_, osys = self.problem.system, self.problem.observed
        log = self.problem.measured
        if log is not None:  # no plant: the measurements are read
            pl, m = None, ob.estimator_inputs(osys, self.estimator, *log.read(t))
        else:
            pl = pt.plant(sys_, self.T, self.X, self.z, U, theta)
            m = (
                self._measure(t, pl, U_rate, theta)
                if measured is None
                else ob.estimator_inputs(osys, self.estimator, *measured)
            )
        obs = ob.observer(osys, self.T_hat, self.L1, m, self.z_hat, U, self.est.theta_hat)
        return dict(theta=theta, U=U, plant=pl, obs=obs)

    def _measure(self, t: float, pl: dict, U_rate: Array, theta: Array) -> dict:
        """The plant's measurements at ``pl`` (through the sensor) as the observer reads them."""
        sys_, osys = self.problem.system, self.problem.observed
        Y1, Y2, phi = pt.exact_measurements(sys_, pl, U_rate, theta)
        measured = self.sensor.read(t, Y1, Y2)
        if measured is None and osys is sys_:  # exact, on the plant's model: its v, Σ(v), phi
            return ob.estimator_inputs(sys_, self.estimator, Y1, Y2, pl["v"], pl["S"], phi)
        return ob.estimator_inputs(osys, self.estimator, *((Y1, Y2) if measured is None else measured))

    def _begin(self) -> dict:
        """The point at the current time; the end point of the last step unless the
        true θ jumped or a retune happened since."""
        theta = self.problem.theta.at(self.t)
        s = self._start
        if s is None or (s["theta"] is not theta and not np.array_equal(s["theta"], theta)):
            U, U_rate = self.problem.inputs(self.t)
            held = (s["obs"]["Y1"], s["obs"]["Y2"]) if s is not None and self.problem.sample_rate > 0 else None
            s = self._start = self._point(self.t, theta, U, U_rate, held)
            self._pose_rate = None
        return s

    # --- stepping --------------------------------------------------------------------
    def step(self, count: int = 1) -> bool:
        """Advance ``count`` steps; False (and status "diverged") once a value is not finite."""
        return self.advance(count, 0)[0]

    def advance(self, count: int, every: int, fields: set[str] | None = None) -> tuple[bool, dict[str, Array] | None]:
        """``step(count)``, with the state sampled after each step that ends on a multiple of
        ``every`` (0: never): the samples stacked (rows, B, ...), or None if there are none;
        raw states (``raw``) on NumPy, the outputs (``fields`` of them, None: all) on the
        compiled engine, which derives them as it steps. ``derive`` takes either."""
        if self.status != "running":
            return False, None
        if self._compiled is not None:
            return self._compiled.step(self, count, every, fields)
        if not every:
            return self._steps(count), None
        rows, ok, n_end = [], True, self.n + count
        while ok and self.n < n_end:
            ok = self._steps(min(every - self.n % every, n_end - self.n))
            if ok and self.n % every == 0:
                rows.append(self.raw())
        return ok, ({k: np.stack([r[k] for r in rows]) for k in rows[0]} if rows else None)

    def _steps(self, count: int) -> bool:
        with np.errstate(all="ignore"):
            for _ in range(count):
                if self.status != "running" or not self._step():
                    return False
        return True

    def _step(self) -> bool:
        self._begin()
        self.sensor.reserve(2 * self.kmax)  # before any split below: every group reads one pool
        self.sensor.tick()
        p = self.problem
        k = substep_counts(self._err, self._k_last, p.substep_tol, self.kmax, self.B)
        if self.B == 1 or (k == k[0]).all():
            if not self._advance(int(k[0])):
                return False
        else:  # members that need different substeps: advance each group from the same start
            start = {name: getattr(self, name) for name in self._STEP_STATE}
            merged = None
            for kk in np.unique(k):
                for name, value in start.items():
                    setattr(self, name, value)
                self.sensor = copy.deepcopy(start["sensor"])
                if not self._advance(int(kk)):
                    return False
                end = {name: getattr(self, name) for name in self._STEP_STATE}
                merged = end if merged is None else pick(k == kk, end, merged)
            for name, value in merged.items():
                setattr(self, name, value)
        self._k_last = k
        self.n += 1
        self._gram_ring[self.n % len(self._gram_ring)] = self._gram
        return True

    def _advance(self, k: int) -> bool:
        for j in range(k):
            if not self._substep(k, j):
                return False
        return True

    def _substep(self, k: int, j: int) -> bool:
        p = self.problem
        h = self.h / k
        t1 = self.n * self.h + (j + 1) * h
        U1, U1_rate = p.inputs(t1)
        if p.measured is not None:  # no plant: the measurements are read
            m1 = ob.estimator_inputs(p.observed, self.estimator, *p.measured.read(t1))
            X1, z1, p1 = self.X, self.z, None
        else:
            X1, z1, p1, m1 = self._plant_substep(k, h, t1, U1, U1_rate)
        self._observer_substep(k, h, t1, U1, X1, z1, p1, m1)
        return self.status == "running"

    def _plant_substep(self, k: int, h: float, t1: float, U1: Array, U1_rate: Array) -> tuple:
        """The plant and its measurements over one substep, from the step's start point."""
        T, sys_ = self.T, self.problem.system
        s0 = self._start
        theta, p0 = s0["theta"], s0["plant"]
        a0, b0 = p0["a"], p0["b"]
        X_euler = self.X + h * p0["f"]
        if T.order == 2:
            # Predictor-corrector: Euler gives the end coefficients of the patch, which is
            # then advanced exactly; X by the trapezoidal rule, its tyre forces by the
            # exponentially fitted quadrature, the rest at the predictor.
            v_p = sys_.v(X_euler, U1)
            a_p = sys_.source(theta, v_p)
            z1 = T.step(self.z, a0, b0, a_p, sys_.h2(v_p), k)
            C1 = T.contributions(T.W1, z1)
            forces = fitted_integral(h, 0.5 * (a0 + a_p), p0["C"], C1, p0["rest"], pt.drive_rest(sys_, T, z1, a_p, v_p))
            inv, fwd = self.vartheta_matrices.plant[k]
            X1 = mv(inv, mv(fwd, self.X) + mv(sys_.G1, forces))
            self._err = np.abs(X1 - X_euler).max(axis=-1) / (1.0 + np.abs(X1).max(axis=-1))
        else:
            z1, X1, C1 = T.step(self.z, a0, b0, a0, b0, k), X_euler, None
        p1 = pt.plant(sys_, T, X1, z1, U1, theta, C1)
        return X1, z1, p1, self._measure(t1, p1, U1_rate, theta)

    def _observer_substep(
        self, k: int, h: float, t1: float, U1: Array, X1: Array, z1: Array, p1: dict | None, m1: dict
    ) -> None:
        """The estimator and the observer over one substep, on the measurements m1 (from
        the plant or a log), and the step's state committed; status "diverged" if a
        value is not finite. The observer runs its own model (``Problem.observed``)."""
        p, sys_ = self.problem, self.problem.observed
        s0 = self._start
        o0 = s0["obs"]
        e0 = self.est
        e1 = self.estimator.step(e0, o0["u"], m1["u"], (o0["Z1"], m1["Z1"]), h)
        a_hat1 = sys_.source(e1.theta_hat, m1["vm"], m1["S"])
        z_hat1 = self.T_hat.step(self.z_hat, o0["a_hat"], o0["Y1"], a_hat1, m1["Y1"], k)
        o1 = ob.observer(sys_, self.T_hat, self.L1, m1, z_hat1, U1, e1.theta_hat, a_hat1)
        Mx, M = self.vartheta_matrices.observer[k]
        if p.vartheta == 0.0:
            g_int = h * (mv(sys_.G1, o0["K1z_hat"]) + o0["g_rest"])
        else:
            g_int = mv(
                sys_.G1, fitted_integral(h, 0.5 * (o0["a_hat"] + a_hat1), o0["C"], o1["C"], None, None)
            ) + 0.5 * h * (o0["g_rest"] + o1["g_rest"])
        X_hat1 = mv(Mx, self.X_hat) + mv(M, g_int)
        if not np.isfinite(X1.sum() + X_hat1.sum() + e1.theta_hat.sum()):
            self.status = "diverged"
            self.message = f"diverged at t = {t1:.6g} s"
            return
        pose = p.system.pose
        if pose is not None and p1 is not None:  # Heun, display only; the end rate is reused as the next start
            d0 = self._pose_rate if self._pose_rate is not None else pose(self.X, self.pose)
            d1 = pose(X1, self.pose + h * d0)
            self.pose = self.pose + 0.5 * h * (d0 + d1)
            self._pose_rate = d1
        self._gram = self._gram + 0.5 * h * (e0.P + e1.P)
        self.X, self.z, self.est, self.z_hat, self.X_hat = X1, z1, e1, z_hat1, X_hat1
        self._start = dict(theta=s0["theta"], U=U1, plant=p1, obs=o1)

    # --- outputs ---------------------------------------------------------------------
    def raw(self) -> dict[str, Array]:
        """The state at the current time (arrays are never changed in place later)."""
        if self._compiled is not None:
            return self._compiled.raw(self)
        s = self._begin()
        W = len(self._gram_ring) - 1
        gram_old = self._gram_ring[(self.n - W) % (W + 1)] if self.n >= W else 0.0
        raw = dict(
            t=np.full(self.B, self.t),
            X_hat=self.X_hat,
            U=s["U"],
            theta_hat=self.est.theta_hat,
            phi_f=self.est.phi_f,
            K1z_hat=_drive(s["obs"]["K1z_hat"], s["obs"].get("rest")),
            Y1=s["obs"]["Y1"],
            Y2=s["obs"]["Y2"],
            z_hat_state=self.z_hat,
            pe_gram=(self._gram - gram_old) / (W * self.h),
        )
        if s["plant"] is not None:  # the truth, where there is a plant (not on a log)
            K1z = _drive(s["plant"]["K1z"], s["plant"].get("rest"))
            raw.update(X=self.X, theta=s["theta"], K1z=K1z, z_state=self.z, pose=self.pose)
        else:  # on a log: the measurements the observer predicts, against the measured (the innovation)
            raw.update(zip(("Y1_hat", "Y2_hat"), self._predicted(s["U"])))
        return raw

    def predicted(self, U: Array) -> tuple[Array, Array]:
        """Ŷ1, Ŷ2 now, at the input ``U``: what the observer predicts the sensors read."""
        return self._predicted(U)

    def _predicted(self, U: Array) -> tuple[Array, Array]:
        """Ŷ1, Ŷ2: the boundary measurements (eq:Y1, eq:Y2) of a plant in the observer's
        state X̂, ẑ with θ = θ̂ (docs/logs.md), on the observer's model."""
        sys_ = self.problem.observed
        theta_hat = self.est.theta_hat
        pl = pt.plant(sys_, self.T_hat, self.X_hat, self.z_hat, U, theta_hat)
        Y1, Y2, _ = pt.exact_measurements(sys_, pl, self.problem.inputs(self.t)[1], theta_hat)
        return Y1, Y2

    def derive(self, raw: dict[str, Array], fields: set[str] | None = None) -> dict[str, Array]:
        """``Outputs.derive`` on this run's current grids."""
        return self.outputs.derive(raw, fields)

    def sample(self, fields: set[str] | None = None) -> dict[str, Array]:
        """The outputs at the current time (``derive(raw())``; the compiled engine derives
        them in its kernel, as it does for the samples of ``advance``)."""
        if self._compiled is not None:
            return self.derive(self._compiled.sample(self), fields)
        return self.derive(self.raw(), fields)
