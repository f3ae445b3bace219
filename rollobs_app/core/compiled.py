"""The compiled engine: a ``Simulation``'s state packed for the numba kernels of
``core.kernels``, stepped there, and unpacked again (docs/model.md, "Engines").

``numerics.engine`` chooses: "numpy" (the reference, any ``System``), "numba" (this
engine; a problem it cannot run is refused in one line) or "auto" (numba where the
problem allows it and numba imports, NumPy otherwise). A problem runs compiled when
(``Problem.not_compiled``)

* its ``System`` has a ``CompiledForm`` (the vehicle's has; a general system opts in
  by giving one, see ``system.CompiledForm``) and at most two transport components,
* its inputs are a ``SteeringBank`` (every scenario's are), or a measured log.

While it runs, the engine owns the state; ``unpack`` hands it back to the Simulation
(before a retune, or a switch of engine), exactly, so a run can change engine at any
step boundary. numba is imported on first use only.
"""

from __future__ import annotations

import math
import os
import threading

import numpy as np

from .outputs import SCALAR_SERIES
from .signals import Steering, SteeringBank

Array = np.ndarray
_lock = threading.Lock()


def available() -> str | None:
    """None when numba imports, else why not."""
    try:
        import numba  # noqa: F401
    except ImportError as e:  # pragma: no cover - numba is a dependency
        return f"numba does not import ({e})"
    return None


def choose(engine: str, problem) -> str:
    """The engine that runs ``problem`` when ``engine`` is asked: "numpy" or "numba".
    "numba" on a problem it cannot run is refused by ``Problem`` itself; "auto" falls back
    to NumPy then, and when numba does not import."""
    if engine == "numpy":
        return "numpy"
    why = problem.not_compiled() or available()
    if engine == "numba" and why:
        raise ValueError(f"engine 'numba' cannot run this problem: {why}; use 'auto' or 'numpy'")
    return "numpy" if why else "numba"


def kernels():
    """The compiled kernels module (imports numba, compiles or loads from the cache)."""
    with _lock:  # numba caches next to the module, or in the user's cache where that is read-only
        from . import kernels as k

        return k


def is_compiled(batch: bool = False) -> bool:
    """True once the kernels are compiled, or loaded from the cache, in this process
    (``batch``: the parallel kernel of a batch of more than one)."""
    import sys

    k = sys.modules.get(f"{__package__}.kernels")
    return k is not None and bool((k.members_chunk if batch else k.advance).signatures)


def _in_cache(kernel) -> bool:
    """Whether numba's on-disk cache holds ``kernel`` (its index file exists; numba has no
    public call for this, so any surprise counts as "yes" and stays quiet)."""
    try:
        return os.path.exists(kernel._cache._cache_file._index_path)
    except Exception:  # pragma: no cover - another numba version
        return True


def _b(x, B: int, tail: tuple[int, ...]) -> Array:
    """``x`` broadcast to (B, *tail), as a fresh C-ordered float array."""
    return np.array(np.broadcast_to(np.asarray(x, dtype=float), (B,) + tail), dtype=float, order="C")


def _steering(problem, B: int, nU: int, nz: int) -> tuple:
    """The inputs as ``kernels.steer`` takes them: a ``SteeringBank``'s parameters, and a
    measured log's samples (t, U, dU/dt, Y1, Y2, whether there is one)."""
    m = problem.measured
    bank = problem.inputs if m is None else SteeringBank([(Steering(),) * nU] * B)
    if m is None:
        log = (
            np.zeros(2),
            np.zeros((2, nU)),
            np.zeros((2, nU)),
            np.zeros((2, nz)),
            np.zeros((2, nz)),
            np.zeros(1, dtype=np.bool_),
        )
    else:
        log = tuple(np.ascontiguousarray(a, dtype=float) for a in (m.t, m.U, m.U_rate, m.Y1, m.Y2)) + (
            np.ones(1, dtype=np.bool_),
        )
    lane = np.zeros((B, nU, 8))
    chirp = np.zeros((B, nU, 9))
    tT, tV, tS = np.zeros((B, nU, 2)), np.zeros((B, nU, 2)), np.zeros((B, nU, 1))
    kinds = np.array([p in bank.kinds for p in ("lane_change", "chirp", "table")])
    for part in bank._extra:
        name = type(part).__name__
        if name == "_LaneChanges":
            lane = np.stack([part.A1, part.A2, part.t0, part.T1, part.Th, part.T2, part.w1, part.w2], -1)
        elif name == "_Chirps":
            chirp = np.stack(
                [part.A, part.t0, part.f0, part.f1, part.T, part.log.astype(float), part.k, part.c, part.phi_end], -1
            )
        else:
            tT, tV, tS = part.T, part.V, part.slope
    blend = np.zeros((B, nU, 4)) if bank.blend is None else bank.blend
    c = lambda a: np.ascontiguousarray(a, dtype=float)  # noqa: E731
    return (
        c(bank._A2),
        c(bank._w2),
        c(bank._p2),
        c(bank._c2),
        c(lane),
        c(chirp),
        c(tT),
        c(tV),
        c(tS),
        kinds,
        c(blend),
        log,
    )


class Compiled:
    """A Simulation's state and parameters as the kernels take them."""

    def __init__(self, sim, report=None) -> None:
        self.k = kernels()
        p, sys_ = sim.problem, sim.problem.system
        B, nX, nz, nU = sim.B, sys_.nX, sys_.nz, sys_.nU
        T, Th = sim.T, sim.T_hat
        s0 = sim._begin()
        est = sim.est
        f = lambda a: np.array(a, dtype=float, copy=True, order="C")  # noqa: E731
        pl, ob = s0["plant"], s0["obs"]
        if pl is None:  # a measured log: no plant; its arrays are placeholders the kernels keep as they are
            pl = dict(
                a=np.zeros((B, nz)),
                b=np.zeros((B, nz)),
                C=np.zeros((B, nz, nz)),
                f=np.zeros((B, nX)),
                K1z=np.zeros((B, nz)),
            )
        self.logged = p.measured is not None
        self.st = (
            f(sim.X),
            f(sim.X_hat),
            f(sim.z),
            f(sim.z_hat),
            f(est.filters),
            f(est.RQ),
            f(est.theta_hat),
            f(est.P),
            f(est.p),
            f(sim.pose),
            f(sim._S),
            f(np.zeros(B) if sim._err is None else sim._err),
            np.array(sim._k_last, dtype=np.int64),
        )
        prate = sim._pose_rate
        self.start = (
            f(s0["theta"]),
            f(s0["U"]),
            f(pl["a"]),
            f(pl["b"]),
            f(pl["C"]),
            f(pl["f"]),
            f(pl["K1z"]),
            f(ob["u"]),
            f(ob["Z1"][:, 0]),
            f(ob["Y1"]),
            f(ob["Y2"]),
            f(ob["a_hat"]),
            f(ob["C"]),
            f(ob["K1z_hat"]),
            f(ob["g_rest"]),
            f(np.zeros((B, 3)) if prate is None else prate),
            np.full(B, prate is not None),
        )
        se = sim.sensor
        held = se.held if se.held is not None else (np.zeros((B, nz)), np.zeros((B, nz)))
        self.sens = [
            f(np.stack(se.std, 1)),
            f(np.stack(se.noise, 1)),
            f(np.stack(held, 1)),
            np.full(B, se.sample_k, dtype=np.int64),
            np.full(B, se.held is not None),
            se.pool,
            se.pos,
            np.array([float(se.sample_rate), float(se.noisy)]),
        ]
        M = lambda d, i: np.stack([_b(d[kk][i], B, (nX, nX)) for kk in sorted(d)], 1)  # noqa: E731
        W = lambda G: f(G.W1.reshape(B, nz, nz, -1))  # noqa: E731
        W1, Wh = W(T), W(Th)
        lam = lambda G: f(G.cfl / G.dt) if T.order == 1 else np.zeros((B, nz))  # noqa: E731
        order2 = T.order == 2
        self.par = (
            _b(sys_.A1, B, (nX, nX)),
            _b(sys_.A2, B, (nz, nX)),
            _b(sys_.G1, B, (nX, nz)),
            _b(sys_.G2, B, (nz, nU)),
            np.stack([_b(getattr(sys_.compiled, n), B, (nz,)) for n in ("s", "mu_c", "mu_s", "v_s")]),
            float(sys_.compiled.c),
            float(sys_.compiled.c_inv),
            f(sim.L1),
            f(sim.estimator.rho[:, 0]),
            f(sim.estimator.psi[:, 0]),
            f(sim.estimator.Gamma),
            float(p.vartheta),
            W1,
            np.abs(W1).sum(-1) > 0,
            Wh,
            np.abs(Wh).sum(-1) > 0,
            int(T.order),
            int(T.m) if order2 else 1,
            f(T.tau) if order2 else np.zeros(2),
            f(T._frac) if order2 else np.zeros(2),
            lam(T),
            lam(Th),
            M(sim.theta_matrices.observer, 0),
            M(sim.theta_matrices.observer, 1),
            M(sim.theta_matrices.plant, 0),
            M(sim.theta_matrices.plant, 1),
            _b(0.0 if sys_.compiled.pose_speed is None else sys_.compiled.pose_speed, B, ()),
            sys_.pose is not None,
        )
        self.og = self._output_grids(sim)
        self.sched = (f(p.theta.times), f(p.theta.values))
        self.sp = _steering(p, B, nU, nz)
        self.meta = np.array([float(sim._err is not None), float(sim.kmax), float(p.substep_tol), 0.0])
        self.rate = float(se.sample_rate)
        self.threads = 1 if B == 1 else min(B, self.k.numba.config.NUMBA_NUM_THREADS)
        compiled = self.k.advance if self.threads == 1 else self.k.members_chunk
        if not compiled.signatures:  # the first use in this process: compile, or load the cache
            if report is not None and not _in_cache(compiled):
                report("compiling (first run only)…")
            self.step(sim, 0, 0)

    def _advance(self, *args):
        if self.threads == 1:
            return self.k.advance(*args)
        return self.k.advance_batch(*args, self.threads)

    @staticmethod
    def _output_grids(sim) -> tuple:
        """What ``Outputs.derive`` reads of the grids, for ``kernels.derive``."""
        T, Th, out = sim.T, sim.T_hat, sim.outputs
        f = lambda a: np.array(a, dtype=float, order="C")  # noqa: E731
        i = lambda a: np.array(a, dtype=np.int64, order="C")  # noqa: E731
        onto = out.onto  # None: the same grid
        if onto is None:
            onto = T.to_out  # a stand-in of the right types; not read
        return (
            *map(f, T.flat_gram(T.G_plain)),
            *map(f, Th.flat_gram(Th.G_plain)),
            *map(f, T.flat_gram(T.G_lyap)),
            i(onto.idx),
            f(onto.w),
            i(T.to_out.idx),
            f(T.to_out.w),
            i(Th.to_out.idx),
            f(Th.to_out.w),
            f(out.P),
            float(out.gamma_V),
            out.onto is None,
            np.ones(2, dtype=np.bool_),
        )

    NAMES = ("X", "X_hat", "U", "theta", "theta_hat", "phi_f", "K1z", "K1z_hat", "Y1", "Y2", "pose", "z", "z_hat")
    # on a measured log: no truth (``vehicle.columns.PLANT_ONLY``'s outputs), Ŷ1 and Ŷ2 instead
    TRUTH = ("X", "theta", "K1z", "pose", "z", "norm_true", "norm_err", "lyapunov_V")

    def _outs(self, rows: int, B: int) -> tuple:
        """Output arrays for ``rows`` samples, in ``kernels.advance``'s order (the
        profiles with no points where they are not wanted)."""
        X, Xh, z, zh, filt, *_ = self.st
        theta0, U0 = self.start[0], self.start[1]
        nx = self.og[8].shape[2] if self.og[-1][0] else 0
        shapes = [a.shape for a in (X, Xh, U0, theta0, theta0, theta0, theta0, theta0, theta0, theta0, self.st[9])]
        shapes += [(B, z.shape[1], nx), (B, z.shape[1], nx), (B, 5), theta0.shape, theta0.shape]
        return tuple(np.empty((rows,) + sh) for sh in shapes)

    def _named(self, outs: tuple, rows: slice | int, scalars: bool) -> dict:
        """The samples ``rows`` of ``outs`` by output name (on a log without the truth's,
        with Ŷ1, Ŷ2)."""
        out = dict(zip(self.NAMES, (a[rows] for a in outs)))
        if scalars:
            out.update(zip(SCALAR_SERIES, np.moveaxis(outs[13][rows], -1, 0)))
        if self.logged:
            for name in self.TRUTH:
                out.pop(name, None)
            out["Y1_hat"], out["Y2_hat"] = outs[14][rows], outs[15][rows]
        return out

    def step(self, sim, count: int, every: int, fields: set[str] | None = None) -> tuple[bool, dict | None]:
        """``count`` steps of ``sim`` (its n, status and ring updated), with the outputs
        sampled after each step that ends on a multiple of ``every`` (0: never), stacked
        (rows, B, ...); ``fields``: only these are needed (None: all). False once diverged."""
        want = self.og[-1]
        want[0] = fields is None or bool({"z", "z_hat"} & fields)
        want[1] = fields is None or bool(set(SCALAR_SERIES) & fields)
        se = sim.sensor
        if se.noisy:
            draws = count if self.rate == 0 else math.ceil(count * sim.h * self.rate) + 2
            se.reserve(2 * draws)
            self.sens[5], self.sens[6] = se.pool, se.pos
        n0 = sim.n
        rows = (n0 + count) // every - n0 // every if every else 0
        outs = self._outs(rows, sim.B)
        with np.errstate(all="ignore"):
            done, fail = self._advance(
                count,
                n0,
                sim.h,
                self.st,
                self.start,
                tuple(self.sens),
                self.par,
                self.sched,
                self.sp,
                sim._S_ring,
                self.meta,
                every,
                outs,
                self.og,
            )
        sim.n += int(done)
        samples = None
        filled = (n0 + done) // every - n0 // every if every else 0
        if filled:  # the outputs, derived in the kernel (Outputs.derive passes them on)
            samples = self._named(outs, slice(0, filled), want[1])
            if not want[0]:  # not derived (np.empty's contents)
                samples.pop("z", None)
                del samples["z_hat"]
            t = (np.arange(filled) + n0 // every + 1) * every * sim.h
            samples["t"] = np.repeat(t[:, None], sim.B, 1)
        if fail >= 0:
            sim.status, sim.message = "diverged", f"diverged at t = {fail:.6g} s"
            return False, samples
        return True, samples

    def sample(self, sim) -> dict[str, Array]:
        """``Simulation.sample`` of the current state, derived by the kernel as the samples
        of ``step`` are (so a sink and the Trajectory see the same numbers, to the bit)."""
        self.og[-1][:] = True
        outs = self._outs(1, sim.B)
        self.k.advance(
            0,
            sim.n,
            sim.h,
            self.st,
            self.start,
            tuple(self.sens),
            self.par,
            self.sched,
            self.sp,
            sim._S_ring,
            self.meta,
            -1,
            outs,
            self.og,
        )
        out = self._named(outs, 0, True)
        out["t"] = np.full(sim.B, sim.t)
        return out

    def raw(self, sim) -> dict[str, Array]:
        """``Simulation.raw`` from the packed state (copies: the kernels work in place)."""
        X, Xh, z, zh, filt, RQ, th, Pm, pv, pose, Sg, err, klast = self.st
        theta0, U0, *_ = self.start
        s = self.start
        W = len(sim._S_ring) - 1
        S_old = sim._S_ring[(sim.n - W) % (W + 1)] if sim.n >= W else 0.0
        raw = dict(
            t=np.full(sim.B, sim.t),
            X=X.copy(),
            X_hat=Xh.copy(),
            U=U0.copy(),
            theta=theta0.copy(),
            theta_hat=th.copy(),
            phi_f=filt[:, 2:].copy(),
            K1z=s[6].copy(),
            K1z_hat=s[13].copy(),
            Y1=s[9].copy(),
            Y2=s[10].copy(),
            z_state=z.copy(),
            z_hat_state=zh.copy(),
            pose=pose.copy(),
            pe_gram=(Sg - S_old) / (W * sim.h),
        )
        if self.logged:  # as Simulation.raw on a log: no truth, the predicted measurements
            for name in ("X", "theta", "K1z", "z_state", "pose"):
                del raw[name]
            now = self.sample(sim)
            raw["Y1_hat"], raw["Y2_hat"] = now["Y1_hat"], now["Y2_hat"]
        return raw

    def unpack(self, sim) -> None:
        """Hand the state back to ``sim`` for the NumPy engine (exactly)."""
        from .estimator import EstimatorState

        X, Xh, z, zh, filt, RQ, th, Pm, pv, pose, Sg, err, klast = (a.copy() for a in self.st)
        (theta0, U0, a0, b0, C0, f0, K1z0, u0, Z1_0, Y1_0, Y2_0, ah0, Ch0, K1zh0, gr0, prate, has_prate) = (
            a.copy() for a in self.start
        )
        sim.X, sim.X_hat, sim.z, sim.z_hat, sim.pose, sim._S = X, Xh, z, zh, pose, Sg
        sim.est = EstimatorState(filt, RQ, th, Pm, pv)
        sim._err = err if self.meta[0] > 0 else None
        sim._k_last = klast
        sim._pose_rate = prate if has_prate.all() else None
        sys_ = sim.problem.system
        vm = sys_.h2_inv(Y1_0)
        plant = None if self.logged else dict(v=None, S=None, a=a0, b=b0, C=C0, K1z=K1z0, rest=None, f=f0)
        obs = dict(
            vm=vm,
            S=sys_.Sigma(vm),
            Z1=Z1_0[:, None],
            u=u0,
            Y1=Y1_0,
            Y2=Y2_0,
            a_hat=ah0,
            C=Ch0,
            K1z_hat=K1zh0,
            g_rest=gr0,
        )
        sim._start = dict(theta=sim.problem.theta.at(sim.t), U=U0, plant=plant, obs=obs)
        std, noise, held, sample_k, has_held, pool, pos, _ = self.sens
        se = sim.sensor
        se.noise = (noise[:, 0].copy(), noise[:, 1].copy())
        se.held = (held[:, 0].copy(), held[:, 1].copy()) if has_held.all() else None
        se.sample_k = int(sample_k[0])
        se.pool, se.pos = pool, pos.copy()
