"""The compiled engine: a ``Simulation``'s state packed for the numba kernels of
``core.kernels``, stepped there, and unpacked again (docs/model.md, "Engines").

``numerics.engine`` chooses: "numpy" (the reference, any ``System``), "numba" (this
engine; a problem it cannot run is refused in one line) or "auto" (numba where the
problem allows it and numba imports, NumPy otherwise). A problem runs compiled when
(``Problem.not_compiled``)

* its ``System`` has a ``CompiledForm`` (every bundled model's has; a general system
  opts in by giving one, see ``system.CompiledForm``) and at most two transport
  components,
* its inputs are a ``SteeringBank`` (every scenario's are), or a measured log.

While it runs, the engine owns the state; ``unpack`` hands it back to the Simulation
(before a retune, or a switch of engine), exactly, so a run can change engine at any
step boundary. numba is imported on first use only.
"""

from __future__ import annotations

import math
import os
import sys
import threading
from pathlib import Path

import numpy as np

from . import records as rec
from .measured import Measured
from .outputs import SCALAR_SERIES
from .signals import Steering, SteeringBank

Array = np.ndarray
_lock = threading.Lock()
# how long the first compilation takes [s], cold cache, idle machine, as ``rollobs bench``
# measures it (docs/benchmarks.md, "Compile and start-up"): what the dashboard and the CLI
# say to expect while it compiles. The first ``rollobs serve`` took 72 s from the page's
# opening (the page's run and its software WebGL share the cores); ``rollobs run`` alone
# takes less (about 40 s of CPU on the critical path). A single run and a batch share the
# kernel (``kernels.members_chunk``), so a batch after a single run compiles nothing more.
COMPILE_SECONDS = {False: 70.0, True: 70.0}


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
        _arraymath_without_scipy()
        from . import kernels as k

        return k


def _arraymath_without_scipy() -> None:
    """Import numba's array maths before numba does, with ``scipy.linalg.cython_blas``
    hidden. numba imports it on its first compilation or cache load, and it imports
    scipy.linalg (0.12–0.3 s of a warm ``rollobs run``) only to see whether BLAS is there
    for ``np.correlate`` and ``np.convolve``, which no kernel uses: without it they take
    numba's own loop. ``np.dot`` and ``np.linalg`` look for BLAS again when compiled, and
    scipy itself imports as before."""
    blas = "scipy.linalg.cython_blas"
    if "numba.np.arraymath" in sys.modules or blas in sys.modules:
        return
    sys.modules[blas] = None  # an import of it raises ImportError
    try:
        import numba.np.arraymath  # noqa: F401
    finally:
        del sys.modules[blas]


def is_compiled(batch: bool = False) -> bool:
    """True once the kernels are compiled, or loaded from the cache, in this process
    (``batch``: for a batch of more than one; the same step loop as a single run's)."""
    loop = getattr(sys.modules.get(f"{__package__}.kernels"), "members_chunk", None)
    return loop is not None and bool(loop.signatures)  # (None while another thread imports it)


def _in_cache(kernel) -> bool:
    """Whether numba's on-disk cache holds ``kernel`` (its index file exists; numba has no
    public call for this, so any surprise counts as "yes" and stays quiet)."""
    try:
        return os.path.exists(kernel._cache._cache_file._index_path)
    except Exception:  # pragma: no cover - another numba version
        return True


def in_cache(batch: bool = False) -> bool:
    """Whether numba's on-disk cache holds the step loop (of a single run, or with
    ``batch`` of a batch: the same), so that a first use in a process loads it rather
    than compiles it."""
    k = kernels()
    return _in_cache(k.members_chunk)


def compile_child() -> None:
    """A child process of ``Compiled._compile_in_two``: compile the kernels named on stdin
    (pickled (name, argument types) pairs) into numba's on-disk cache."""
    import pickle

    k = kernels()
    for name, sig in pickle.loads(sys.stdin.buffer.read()):
        getattr(k, name).compile(sig)


def inputs(problem) -> tuple[rec.Steering, rec.Log]:
    """The inputs as ``kernels.inputs`` takes them: a ``SteeringBank``'s record, and a
    measured log's (``records.Log``; a blank one where there is a plant). On a log the
    steering is a blank bank's (not read)."""
    m, nU = problem.measured, problem.system.nU
    if m is None:
        return problem.inputs.record(), Measured.no_record(nU, problem.system.nz)
    return SteeringBank([(Steering(),) * nU] * problem.batch).record(), m.record()


def params(sim) -> rec.Params:
    """What a step of ``sim`` reads and does not change, as the kernels take it
    (``records.Params``): the System's matrices and compiled form, the gains, the
    ϑ-method's matrices and both grids, packed by their own ``record``."""
    p, sys_ = sim.problem, sim.problem.system
    B, nX, nz, nU = sim.B, sys_.nX, sys_.nz, sys_.nU
    cf, est = sys_.compiled, sim.estimator
    return rec.Params(
        A1=rec.batched(sys_.A1, B, (nX, nX)),
        A2=rec.batched(sys_.A2, B, (nz, nX)),
        G1=rec.batched(sys_.G1, B, (nX, nz)),
        G2=rec.batched(sys_.G2, B, (nz, nU)),
        form=cf.record(B, nz, sys_.has_rest),
        L1=rec.floats(sim.L1),
        rho=rec.floats(est.rho[:, 0]),
        psi=rec.floats(est.psi[:, 0]),
        Gamma=rec.floats(est.Gamma),
        vartheta=float(p.vartheta),
        matrices=sim.vartheta_matrices.record(B),
        T=sim.T.record(B),
        T_hat=sim.T_hat.record(B),
        kmax=int(sim.kmax),
        tol=float(p.substep_tol),
        pose_body=rec.batched(0.0 if cf.pose is None else cf.pose, B, (3, 1 + nX)),
        has_pose=sys_.pose is not None,
    )


class Compiled:
    """A Simulation's state and parameters as the kernels take them (``core.records``)."""

    def __init__(self, sim, report=None) -> None:
        self.k = kernels()
        p = sim.problem
        self.logged = p.measured is not None
        self.st, self.start = sim.record()
        self.sens = sim.sensor.record()
        self.par = params(sim)
        self.og = sim.outputs.record()
        self.sched = p.theta.record()
        self.sp, self.log = inputs(p)
        self.rate = float(sim.sensor.sample_rate)
        self.threads = 1 if sim.B == 1 else min(sim.B, self.k.numba.config.NUMBA_NUM_THREADS)
        compiled = self.k.members_chunk  # the step loop, of a single run and a batch
        if not compiled.signatures:  # the first use in this process: compile, or load the cache
            if not _in_cache(compiled):
                if report is not None:
                    report("compiling (first run only)…")
                if (os.cpu_count() or 1) > 1:
                    self._compile_in_two(sim)
            self.step(sim, 0, 0)

    def _signatures(self, sim) -> dict[str, tuple]:
        """The argument types of the step loops' big callees, as the loops call them
        (numba's types of the records this Compiled passes, and int64, float64, bool)."""
        from numba import typeof, types

        i, f, yes = types.int64, types.float64, types.boolean
        st, s, par, k = self.st, self.start, self.par, self.k
        nX, nz, n, nh = st.X.shape[1], st.z.shape[1], st.z.shape[2], st.z_hat.shape[2]
        ws = typeof(k.scratch(nX, nz, s.U.shape[1], n, nh))
        t = lambda *xs: tuple(typeof(x) for x in xs)  # noqa: E731
        outs = self._outs(1, sim.B, True)
        return {
            "_point": (i, f) + t(st, s, self.sens, par, self.sched, self.sp, self.log) + (yes,),
            "_plant_substep": (i, i, i, f, f, f)
            + t(st, s, self.sens, par.A1, par.A2, par.G1, par.G2, par.form, par.rho, par.matrices, par.T)
            + (ws,),
            "_predicted": (i, f)
            + t(st, s, par.A1, par.A2, par.G1, par.G2, par.form, par.T_hat, self.sp, self.log)
            + t(outs.Y1_hat[0, 0], outs.Y2_hat[0, 0]),
            "_observer_substep": (i, i, i, f, f, f, f, yes)
            + t(st, s, par.G1, par.G2, par.L1, par.rho, par.psi, par.Gamma)
            + (f,)
            + t(par.matrices, par.T_hat, par.pose_body)
            + (yes, yes)
            + t(par.form.h1)
            + (ws,),
            "sample_member": (i, i, i, f, i) + t(st, s, self.og, rec.Want(True, True), outs) + (yes,),
        }

    # the first compilation on two cores: these callees in a child process, the others here,
    # then the step loop here, which loads the child's from numba's on-disk cache
    IN_CHILD = ("_observer_substep", "sample_member")

    def _compile_in_two(self, sim) -> None:
        """Compile the step loop's big callees into numba's on-disk cache in two processes
        at once (this one and a child), before the step loop links them: numba compiles
        one function at a time, and a function's compilation re-optimises its callees'
        code, so the loop's own compilation is the last and largest. If the child fails,
        the loop compiles what it lacks itself."""
        import pickle
        import subprocess

        sigs = self._signatures(sim)
        root = str(Path(__file__).resolve().parents[2])
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, (root, os.environ.get("PYTHONPATH")))))
        child = subprocess.Popen(
            [sys.executable, "-c", f"from {__name__} import compile_child; compile_child()"],
            stdin=subprocess.PIPE,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            env=env,
        )
        try:
            child.stdin.write(pickle.dumps([(name, sigs[name]) for name in self.IN_CHILD]))
            child.stdin.close()
            for name in sigs:
                if name not in self.IN_CHILD:
                    getattr(self.k, name).compile(sigs[name])
        finally:
            child.wait()

    def _advance(self, *args):
        return self.k.advance_batch(*args, self.threads)

    def _args(self, want: rec.Want, outs: rec.Outputs) -> tuple:
        """The records, in the kernels' order (after nsteps, n0, h, every)."""
        return self.st, self.start, self.sens, self.par, self.sched, self.sp, self.log, self.og, want, outs

    # the outputs a sample has, by ``records.Outputs`` name (and SCALAR_SERIES where asked)
    NAMES = ("X", "X_hat", "U", "theta", "theta_hat", "phi_f", "K1z", "K1z_hat", "Y1", "Y2", "pose", "z", "z_hat")
    # on a measured log: no truth (``models.base.PLANT_ONLY``'s outputs), Ŷ1 and Ŷ2 instead
    TRUTH = ("X", "theta", "K1z", "pose", "z", "norm_true", "norm_err", "lyapunov_V")

    def _outs(self, rows: int, B: int, profiles: bool) -> rec.Outputs:
        """Output arrays for ``rows`` samples (``records.Outputs``; the profiles with no points
        where they are not wanted)."""
        st, s = self.st, self.start
        nx = self.og.out_idx.shape[2] if profiles else 0
        e = lambda a: np.empty((rows,) + a.shape)  # noqa: E731
        z = np.empty((rows, B, st.z.shape[1], nx))
        return rec.Outputs(
            X=e(st.X),
            X_hat=e(st.X_hat),
            U=e(s.U),
            theta=e(s.theta),
            theta_hat=e(s.theta),
            phi_f=e(s.theta),
            K1z=e(s.theta),
            K1z_hat=e(s.theta),
            Y1=e(s.theta),
            Y2=e(s.theta),
            pose=e(st.pose),
            z=z,
            z_hat=np.empty(z.shape),
            norm_true=np.empty((rows, B)),
            norm_hat=np.empty((rows, B)),
            norm_err=np.empty((rows, B)),
            pe_level=np.empty((rows, B)),
            lyapunov_V=np.empty((rows, B)),
            Y1_hat=e(s.theta),
            Y2_hat=e(s.theta),
        )

    def _named(self, outs: rec.Outputs, rows: slice | int, scalars: bool) -> dict:
        """The samples ``rows`` of ``outs`` by output name (on a log without the truth's,
        with Ŷ1, Ŷ2)."""
        out = {name: getattr(outs, name)[rows] for name in self.NAMES}
        if scalars:
            out.update((name, getattr(outs, name)[rows]) for name in SCALAR_SERIES)
        if self.logged:
            for name in self.TRUTH:
                out.pop(name, None)
            out["Y1_hat"], out["Y2_hat"] = outs.Y1_hat[rows], outs.Y2_hat[rows]
        return out

    def step(self, sim, count: int, every: int, fields: set[str] | None = None) -> tuple[bool, dict | None]:
        """``count`` steps of ``sim`` (its n, status and ring updated), with the outputs
        sampled after each step that ends on a multiple of ``every`` (0: never), stacked
        (rows, B, ...); ``fields``: only these are needed (None: all). False once diverged."""
        want = rec.Want(
            profiles=fields is None or bool({"z", "z_hat"} & fields),
            scalars=fields is None or bool(set(SCALAR_SERIES) & fields),
        )
        se = sim.sensor
        if se.noisy:
            draws = count if self.rate == 0 else math.ceil(count * sim.h * self.rate) + 2
            se.reserve(2 * draws)
            self.sens = se.pooled(self.sens)
        n0 = sim.n
        rows = (n0 + count) // every - n0 // every if every else 0
        outs = self._outs(rows, sim.B, want.profiles)
        with np.errstate(all="ignore"):
            done, fail = self._advance(count, n0, sim.h, every, *self._args(want, outs))
        sim.n += int(done)
        samples = None
        filled = (n0 + done) // every - n0 // every if every else 0
        if filled:  # the outputs, derived in the kernel (Outputs.derive passes them on)
            samples = self._named(outs, slice(0, filled), want.scalars)
            if not want.profiles:  # not derived (np.empty's contents)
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
        want = rec.Want(profiles=True, scalars=True)
        outs = self._outs(1, sim.B, True)
        self._advance(0, sim.n, sim.h, -1, *self._args(want, outs))
        out = self._named(outs, 0, True)
        out["t"] = np.full(sim.B, sim.t)
        return out

    def raw(self, sim) -> dict[str, Array]:
        """``Simulation.raw`` from the packed state (copies: the kernels work in place)."""
        st, s = self.st, self.start
        W = len(st.ring) - 1
        gram_old = st.ring[(sim.n - W) % (W + 1)] if sim.n >= W else 0.0
        rest = self.par.form.rest  # the forces are the whole drive (simulation._drive)
        raw = dict(
            t=np.full(sim.B, sim.t),
            X=st.X.copy(),
            X_hat=st.X_hat.copy(),
            U=s.U.copy(),
            theta=s.theta.copy(),
            theta_hat=st.theta_hat.copy(),
            phi_f=st.filters[:, 2:].copy(),
            K1z=s.K1z + s.rest if rest else s.K1z.copy(),
            K1z_hat=s.K1z_hat + s.rest_hat if rest else s.K1z_hat.copy(),
            Y1=s.Y1.copy(),
            Y2=s.Y2.copy(),
            z_state=st.z.copy(),
            z_hat_state=st.z_hat.copy(),
            pose=st.pose.copy(),
            pe_gram=(st.gram - gram_old) / (W * sim.h),
        )
        if self.logged:  # as Simulation.raw on a log: no truth, the predicted measurements
            for name in ("X", "theta", "K1z", "z_state", "pose"):
                del raw[name]
            now = self.sample(sim)
            raw["Y1_hat"], raw["Y2_hat"] = now["Y1_hat"], now["Y2_hat"]
        return raw

    def unpack(self, sim) -> None:
        """Hand the state back to ``sim`` for the NumPy engine (exactly)."""
        sim.take_back(self.st, self.start)
        sim.sensor.take_back(self.sens)
