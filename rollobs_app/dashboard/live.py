"""The live run behind the dashboard: one simulation thread, a command queue and a
latest-snapshot slot (docs/architecture.md, "Threads").

* ``LiveRun`` owns the ``Simulation``, the scenario and the ring buffers. Only its
  thread touches them; anything else calls the small command methods
  (``edit``, ``pause``, ``reset``, ...), which put a command on the queue.
* Between steps the thread drains the queue (edits of one drain become one retune),
  paces the simulation against the wall clock at the chosen speed and steps it
  through the core's one loop (``core.driver.Driver``), whose sinks are the plot
  ``Ring`` (every ``plot_every`` steps) and a recording; about 25 times a second it
  publishes an immutable ``Snapshot`` (decimated copies of the window, the profiles,
  the pose) into ``latest``. The UI loop only reads ``latest``.
* Memory is bounded: the ring holds at most ``MAX_WINDOW`` seconds of samples, the
  path ``PATH_SECONDS``; events (slider changes, kept so a recording re-simulates)
  are coalesced per drain.
* On a measurement log (``open_log``, docs/logs.md) the log takes the plant's place:
  the observer steps on its measurements at the chosen speed and stops at its end.
  The ring then holds the whole log, and a checkpoint of the run is kept every
  ``CHECKPOINT_SECONDS`` of it: ``seek`` goes back to the one before the time asked for
  and steps on from there, flat out. A gain edit applies from now (the default) or
  re-runs the log from its start (``set_from_start``), then steps flat out back to
  where the run was. The edits are a timeline (``edits``): a seek back re-applies
  those that lie ahead of its checkpoint at their steps, as ``core.driver.run`` applies
  a recording's events; ``forget_edits`` drops the ones after now.

Nothing here imports viser; ``tests/test_live.py`` drives it without a browser.
"""

from __future__ import annotations

import collections
import copy
import dataclasses
import math
import queue
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ..core import compiled
from ..core.driver import Driver
from ..core.driver import run as run_driver
from ..core.metrics import CONVERGENCE_TOL
from ..core.outputs import column_suffix
from ..core.problem import Event
from ..core.simulation import Simulation
from ..errors import ScenarioError
from ..io.logs import Log
from ..io.rrd import RrdWriter
from ..scenario import NOT_ON_A_LOG, RESTART_SECTIONS, Scenario, observers
from .layout import Layout, layout

PLOT_RATE = 100.0  # samples per simulated second in the plot ring buffers [Hz]
MAX_WINDOW = 60.0  # longest plot window [s]
PATH_SECONDS = 20.0  # the planar path kept for the 3D view (a model with a pose) [s of simulated time]
PUBLISH_HZ = 25.0  # snapshots per wall-clock second (the UI pushes each one)
MAX_POINTS = 1000  # per series and frame
SPEEDS = (0.05, 100.0)  # speed range, × real time
# [s of wall time] further behind than this, the pacing gives up catching up (a run
# that cannot go as fast as asked does not pile up a debt); below it, a run starved of
# the CPU for a moment (ten software-rendered pages on two cores) makes up the time
MAX_LAG = 1.0
# a live recording is written RECORD_BATCH frames at a time, or RECORD_SECONDS of wall
# time at most: Rerun keeps an entry per chunk in memory until the file is finalised,
# and a killed server loses at most the last RECORD_SECONDS
RECORD_BATCH = 1000
RECORD_SECONDS = 2.0
MAX_SLOWDOWN = 8  # a run behind its asked speed publishes down to PUBLISH_HZ / MAX_SLOWDOWN
# while the compiled engine compiles (the first start ever) or loads from the cache: the
# share of its time the NumPy run steps, so that the compile (two processes) and the
# browser's rendering get the cores, and the load the GIL; compiling, it also publishes
# at PUBLISH_HZ / MAX_SLOWDOWN
COMPILING_DUTY = 0.25

_EDIT = object()  # an edit's place of a command on the queue: ``_drain`` batches them

HISTORY_RATE = 20.0  # [Hz of simulated time] a run keeps what a pin needs (``Layout.pin_columns``)
HISTORY_SECONDS = 3600.0  # since its t = 0 at this rate, for this long at most, beside the ring
# on a log: [s of log time] between checkpoints, and the most a log keeps (a longer log
# spaces them further); one is ~70 kB, a seek steps on from one at most this far
CHECKPOINT_SECONDS = 1.0
MAX_CHECKPOINTS = 600


def _off(sample: dict[str, np.ndarray]) -> np.ndarray:
    """How far each member's observer is off, (B,): ‖(X̃, z̃)‖ on a plant; on a log, which
    has no truth, the innovation ‖Y1 − Ŷ1‖."""
    if "norm_err" in sample:
        return sample["norm_err"]
    return np.linalg.norm(sample["Y1"] - sample["Y1_hat"], axis=-1)


class Ring:
    """A fixed-capacity ring of rows; ``n`` counts every row ever appended."""

    def __init__(self, capacity: int, ncols: int) -> None:
        self.buf = np.zeros((capacity, ncols))
        self.capacity = capacity
        self.n = 0
        self.held = 0  # the most rows it has held (the rows a ``rewind`` may go forward to again)

    def append(self, row: np.ndarray) -> None:
        self.buf[self.n % self.capacity] = row
        self.n += 1
        self.held = max(self.held, self.n)

    def clear(self) -> None:
        self.n = self.held = 0

    def rewind(self, n: int) -> None:
        """Back to the first ``n`` rows, or forward again to rows it held before (of a
        ring that never wrapped: a log's). The caller knows those rows still hold its
        run (the log source keeps checkpoints only where they do)."""
        if not n <= self.held <= self.capacity:
            raise ValueError(f"cannot rewind a ring that held {self.held} rows (capacity {self.capacity}) to {n}")
        self.n = n

    def __len__(self) -> int:
        return min(self.n, self.capacity)

    def last(self, k: int, stride: int = 1) -> np.ndarray:
        """A copy of (at most) the last k rows, oldest first, keeping only rows whose
        absolute index is a multiple of ``stride`` (so decimated points do not
        flicker from frame to frame), plus always the newest row."""
        k = min(k, len(self))
        if k <= 0:
            return np.zeros((0, self.buf.shape[1]))
        start = self.n - k
        first = start + (-start) % stride
        idx = np.arange(first, self.n, stride)
        if len(idx) == 0 or idx[-1] != self.n - 1:
            idx = np.append(idx, self.n - 1)
        return self.buf[idx % self.capacity]


def decimation(rows: int, max_points: int = MAX_POINTS) -> int:
    return max(1, math.ceil(rows / max_points))


@dataclasses.dataclass(frozen=True, slots=True)
class Snapshot:
    """What the UI shows at one moment; never changed after publication."""

    version: int
    mode: str  # "live" | "playback" | "log" (the live run on a measurement log)
    t: float
    status: str  # "running" | "diverged" | "finished" (playback or a log at its end)
    message: str
    running: bool  # time advancing (not paused)
    speed: float  # requested, × real time
    rtf: float  # achieved real-time factor over the last second
    window: np.ndarray  # (m, len(layout.columns)) decimated rows of the plot window, oldest first
    window_seconds: float
    xi: np.ndarray  # (n_xi,)
    z: np.ndarray  # (2, n_xi) plant bristle deflection [m]
    z_hat: np.ndarray  # (2, n_xi) observer's estimate
    row: np.ndarray  # (len(layout.columns),) the newest sample
    path: np.ndarray  # (k, 3) recent [heading, x, y], oldest first
    scenario: Scenario
    scenario_name: str
    t_change: float | None  # last change of the true θ
    t_converged: float | None  # since then θ̂ within CONVERGENCE_TOL of θ from this time on
    recording: str | None  # path of the .rrd being written
    last_recording: str | None  # newest finished .rrd
    run_id: int  # changes on reset, restart, scenario switch
    engine: str = "numpy"  # what steps the run: "numpy", or "numba" (compiled)
    # while the compiled engine compiles (the first start ever): what the status line says
    # of it, with the time so far and the time expected (``Warming.note``); else ""
    engine_note: str = ""
    follows: int = 0  # ``LiveRun.follows`` when published: the controls resync as it changes
    log: str | None = None  # the measurement log the run is on (its name), if any
    t_end: float | None = None  # the log's duration, or where a live run stops (``play``, ``until``) [s]
    from_start: bool = False  # on a log: edits re-run it from its start
    truth: bool = True  # the run has a plant (not a log): θ, the states and z are known
    known: np.ndarray | None = None  # (len(layout.columns),) the columns the run has (the others are NaN)
    variants: tuple[str, ...] = ()  # the observer variants beside the main one (their names)
    # (m, (nz + 1) × variants): θ̂_1 … θ̂_nz and ‖(X̃, z̃)‖ (on a log ‖Y1 − Ŷ1‖) of each, row by row of window
    variant_window: np.ndarray | None = None
    # on a log: its timeline of edits since its start (``LiveRun.edits``), and how many of
    # them lie ahead of t (a seek back re-applies those at their times)
    edits: tuple[Event, ...] = ()
    edits_ahead: int = 0
    log_samples: int = 0  # on a log: its samples and their median rate [Hz]
    log_rate: float = 0.0

    @property
    def layout(self) -> Layout:
        """The columns of ``window`` and ``row``: its scenario's model's."""
        return layout(self.scenario.model.model)

    def col(self, name: str) -> np.ndarray:
        return self.window[:, self.layout.col[name]]

    def value(self, name: str) -> float:
        return float(self.row[self.layout.col[name]])

    def values(self, key: str) -> np.ndarray:
        """The newest sample of the model's array ``key`` (θ, θ̂, Y1, …), by its index."""
        return self.row[self.layout.idx(key)]


def frozen(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a)
    a.flags.writeable = False
    return a


class Convergence:
    """Tracks the time θ̂ took to converge after the last change of the true θ:
    ``t_converged`` is the start of the current unbroken stretch within ``tol``."""

    def __init__(self, tol: float = CONVERGENCE_TOL) -> None:
        self.tol = tol
        self.theta: np.ndarray | None = None
        self.t_change: float | None = None
        self.t_converged: float | None = None

    def update(self, t: float, theta: np.ndarray, theta_hat: np.ndarray) -> None:
        if self.theta is None or not np.array_equal(theta, self.theta):
            self.t_change = None if self.theta is None else t
            self.theta = theta.copy()
            self.t_converged = None
        ok = bool(np.all(np.abs(theta_hat - theta) <= self.tol * np.abs(theta)))
        if not ok:
            self.t_converged = None
        elif self.t_converged is None:
            self.t_converged = t


@dataclasses.dataclass
class Warming:
    """The compiled engine being made ready in a child process (``LiveRun._warm_engine``):
    compiled into numba's on-disk cache the first time ever (``compiling``), else only
    loaded. Times are of ``LiveRun``'s clock."""

    batch: bool  # the batch kernel (a run with observer variants), else the single run's
    started: float
    compiling: bool | None = None  # None until known (the cache looked at)
    ended: float | None = None  # ready, or failed, at this time
    failed: str | None = None

    @property
    def expected(self) -> float:
        """How long a compilation takes [s], as measured (``compiled.COMPILE_SECONDS``)."""
        return compiled.COMPILE_SECONDS[self.batch]

    def note(self, now: float) -> str:
        """The status line's words while it compiles, else ""."""
        if not self.compiling or self.ended is not None:
            return ""
        so_far = now - self.started
        return (
            f"NumPy engine, **compiling the compiled engine** (first start only): "
            f"{so_far:.0f} s of about {self.expected:.0f} s"
        )


class LiveRun:
    """The simulation thread. ``start()``, then command methods, then ``stop()``.

    ``writer_factory(path, scenario, batch_frames=, batch_seconds=)`` makes the
    recording sink (``RrdWriter`` unless a test gives another). ``clock`` is the wall
    clock that the pacing, the publication rate and the measured speed follow
    (``time.perf_counter`` unless a test gives its own).
    """

    def __init__(
        self,
        scenario: Scenario,
        *,
        name: str | None = None,
        speed: float = 1.0,
        window: float = 10.0,
        running: bool = True,
        writer_factory: Callable[..., Any] = RrdWriter,
        record_dir: str | Path | None = None,
        publish_hz: float = PUBLISH_HZ,
        log: Log | None = None,
        clock: Callable[[], float] = time.perf_counter,
        stop_at_end: bool = False,
    ) -> None:
        self._clock = clock
        self.stop_at_end = stop_at_end  # a live run stops at its scenario's end (Run goes on)
        self._q: queue.Queue = queue.Queue()
        self.notices: queue.Queue = queue.Queue()  # (title, body, color) for the UI to show
        self.latest: Snapshot | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._writer_factory = writer_factory
        self._record_dir = Path(record_dir) if record_dir else Path(tempfile.mkdtemp(prefix="rollobs-rec-"))
        self._publish_dt = 1.0 / publish_hz
        self.published = threading.Event()  # set at each new snapshot (the UI thread waits on it)
        self.slowdown = 1  # publication interval factor: 1, 2, 4 … MAX_SLOWDOWN while the run lags its asked speed
        self._slowdown_at = 0.0
        self._edited_at: int | None = None  # ring rows when an edit was applied: publish once a row shows it
        self.speed = float(np.clip(speed, *SPEEDS))
        self.window_seconds = float(np.clip(window, 1.0, MAX_WINDOW))
        self.running = running
        self._writer = None
        self._recording_path: str | None = None
        self.last_recording: str | None = None
        self._version = 0
        self._run_id = 0
        self.rejections = 0  # edits refused so far (the UI puts those controls back)
        self.follows = 0  # edits the controls follow (``edit(follow=True)``), in the snapshots
        self._paused_by_divergence = False
        # the compiled engine's warm-up (``_warm_engine``) and its end, of the single-run
        # kernel (False) and of the batch's (True: a run with observer variants)
        self._warming: dict[bool, threading.Thread] = {}
        self.warming: dict[bool, Warming] = {}  # what each warm-up is at (any thread reads it)
        self._engine_ready = {False: threading.Event(), True: threading.Event()}
        self.log = log  # a measurement log in place of the plant (None: the simulated plant)
        self.from_start = False  # on a log, edits re-run it from its start (else from now)
        self._load(scenario, name or scenario.meta.name)
        self._publish()

    # --- commands (any thread) ---------------------------------------------------
    def _send(self, command: Callable[..., Any], *args: Any) -> None:
        """Queue ``command(run, *args)`` for the simulation thread: the method itself (one
        under "commands, on the simulation thread", or another of the thread's own)."""
        self._q.put((command, args))

    def edit(self, key: str, value: Any, follow: bool = False) -> None:
        """Set a scenario key from the next step on (friction: θ_i from now on).
        ``follow``: the page's controls follow the change (it did not come from them)."""
        self._q.put((_EDIT, (key, value, follow)))

    def run(self) -> None:
        self._send(LiveRun._run_now)

    def pause(self) -> None:
        self._send(LiveRun._pause_now)

    def step_once(self, steps: int | None = None) -> None:
        """Advance one display frame's worth (``plot_every`` steps) and pause."""
        self._send(LiveRun._step_now, steps)

    def reset(self) -> None:
        """Back to t = 0 with the loaded scenario's own settings."""
        self._send(LiveRun._reset_now)

    def restart(self) -> None:
        """Back to t = 0 keeping the current settings."""
        self._send(LiveRun._restart_now)

    def load(self, scenario: Scenario, name: str | None = None) -> None:
        self._send(LiveRun._load, scenario, name or scenario.meta.name)

    def play(self, scenario: Scenario, name: str, events=(), until: float | None = None) -> None:
        """A fresh run of ``scenario`` from t = 0 (as ``load``) whose timed edits
        ``events`` (``core.problem.Event``) apply at their steps, as a recording's do,
        and which stops at ``until`` (a lecture step: dashboard/lecture.py)."""
        self._send(LiveRun._play_now, scenario, name, tuple(events), until)

    def until(self, t: float | None) -> None:
        """The live run stops at time ``t`` (None: it goes on); Run goes on past it."""
        self._send(LiveRun._until, t)

    def set_speed(self, speed: float) -> None:
        self._send(LiveRun._speed_now, float(speed))

    def set_window(self, seconds: float) -> None:
        self._send(LiveRun._window_now, float(seconds))

    def record(self, on: bool) -> None:
        self._send(LiveRun._record_now, bool(on))

    def open_log(self, log: Log | None) -> None:
        """Run the observer on the measurement ``log`` from its start, with the current
        settings (None: back to the simulated plant)."""
        self._send(LiveRun._log_now, log)

    def seek(self, t: float) -> None:
        """On a log: go to time ``t`` of it (back to a checkpoint, then flat out)."""
        self._send(LiveRun._seek, float(t))

    def set_from_start(self, on: bool) -> None:
        """On a log: edits re-run it from its start (True) or apply from now."""
        self._send(LiveRun._from_start_now, bool(on))

    def forget_edits(self) -> None:
        """On a log: drop the edits of its timeline that lie after now (the run on from
        here has the settings in force now)."""
        self._send(LiveRun._forget_edits)

    @property
    def edits(self) -> list[Event]:
        """On a log: its timeline of edits, by step (those applied so far, then those
        ahead, which the run applies as it reaches them). Read it on the simulation
        thread (``request``)."""
        return self.events + self._ahead

    def finish_recording(self, timeout: float = 10.0) -> str | None:
        """End a recording in progress; the path of the newest finished ``.rrd`` (blocking)."""
        return self.request(lambda run: (run._set_recording(False), run.last_recording)[1], timeout)

    def fork(self, record_dir: str | Path | None = None, publish_hz: float = PUBLISH_HZ) -> LiveRun:
        """A new run that goes on from this one as it is now: its settings, its edits so
        far and still to come, its plot window's rows, the state of its plant and
        observers, to the bit (``Simulation.checkpoint``); running if this one is.
        Started, on its own thread; what is done to one no longer touches the other (a
        classroom's private run: dashboard/classroom.py). On a log: refused
        (``ValueError``)."""
        state = self.request(lambda run: run._fork_state())
        run = LiveRun(
            state["loaded"],
            name=state["name"],
            speed=self.speed,
            window=self.window_seconds,
            running=state["running"],
            record_dir=record_dir,
            stop_at_end=self.stop_at_end,
            publish_hz=publish_hz,
        )
        run._adopt(state)
        return run.start()

    def request(self, fn: Callable[[LiveRun], Any], timeout: float = 5.0) -> Any:
        """``fn(self)`` evaluated on the simulation thread; its result (blocking)."""
        box: queue.Queue = queue.Queue(maxsize=1)
        self._send(lambda run: box.put(_try(fn, run)))
        ok, value = box.get(timeout=timeout)
        if not ok:
            raise value
        return value

    def snapshot(self, timeout: float = 5.0) -> Snapshot:
        """A snapshot published now, once the thread has carried out every command sent
        so far (blocking)."""
        return self.request(lambda run: (run._publish(), run.latest)[1], timeout)

    @property
    def seeking(self) -> bool:
        """On a log: a seek (or a re-run from its start) is under way. Read it on the
        simulation thread (``request``) to see it in step with the commands sent."""
        return self._target is not None

    @property
    def alive(self) -> bool:
        """Whether the simulation thread runs."""
        return self._thread is not None and self._thread.is_alive()

    # --- lifecycle ------------------------------------------------------------------
    def start(self) -> LiveRun:
        self._thread = threading.Thread(target=self._main, name="rollobs-sim", daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout: float = 5.0) -> None:
        """Stop the thread, join it, finalise a recording in progress."""
        self._stop.set()
        self._send(lambda run: None)  # (wakes the thread)
        if self._thread is not None:
            self._thread.join(timeout)
        self._close_writer()

    def __enter__(self) -> LiveRun:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # --- the thread -----------------------------------------------------------------
    def _main(self) -> None:
        try:
            self._loop()
        except Exception as e:  # never die silently: tell the UI, keep the last snapshot
            self.running = False
            self.notices.put(("Simulation thread stopped", f"{type(e).__name__}: {e}", "red"))
            raise

    def _loop(self) -> None:
        self._anchor()
        next_publish = self._clock()
        while not self._stop.is_set():
            timeout = 0.0
            if self._target is not None:  # seeking: flat out
                pass
            elif not (self.running and self.sim.status == "running"):
                timeout = max(0.0, next_publish - self._clock()) if self._dirty else 0.05
                if self._writer is not None:  # paused: the frames so far go to the file
                    self._writer.send()
            else:
                # caught up, it steps again at the next publish, all that is due then: each
                # chunk costs some Python around the compiled steps (a step at a time, 2000
                # wake-ups a second at 1×, took 0.31–0.37 cores per run, against 0.07–0.11 so)
                if self._due() <= 0:
                    timeout = max(0.0, next_publish - self._clock())
            self._drain(timeout)
            if self._stop.is_set():
                break
            if self.sim.engine != self._engine:
                if self._engine_ready[self.sim.B > 1].is_set():
                    self.sim.use_engine(self._engine)
                    self._dirty = True  # the status line names the engine
                elif self._clock() - self.latest_at >= 1.0 and self.engine_note():
                    self._dirty = True  # the compilation's time so far, also while paused
            if self._target is not None:
                self._replay()
                self._advance(self._room(self._target - self.sim.n), deadline=time.perf_counter() + 0.05)
                self._replay()
                if self.sim.n >= self._target or self.sim.status != "running":
                    self._target = None
                    self._anchor()
            elif self.running and self.sim.status == "running":
                self._replay()
                due = self._room(self._due())
                if due > 0:
                    self._advance(due, deadline=time.perf_counter() + 0.02)
                self._scripted()
                self._replay()
                if self._at_end():
                    self.running = False
            now = self._clock()
            shown = self._edited_at is not None and self.ring.n > self._edited_at  # an edit's first plotted row
            # only what changed is published: a paused run sends the browsers nothing
            if self._dirty and (now >= next_publish or shown or not self.running):
                self._publish()
                self._adapt(now)
                dt = self._publish_dt * self.slowdown
                next_publish = max(next_publish + dt, now + 0.5 * dt)

    def _adapt(self, now: float) -> None:
        """Once a second: behind the asked speed, publish half as often (every browser
        renders each frame; on a small machine they take the CPU the run needs); keeping
        up, twice as often again, up to PUBLISH_HZ."""
        if now - self._slowdown_at < 1.0:
            return
        self._slowdown_at = now
        snap = self.latest
        lagging = snap.running and snap.rtf < 0.97 * self.speed
        self.slowdown = min(2 * self.slowdown, MAX_SLOWDOWN) if lagging else max(self.slowdown // 2, 1)
        if snap.engine_note:  # compiling: the fewest frames
            self.slowdown = MAX_SLOWDOWN

    def _warm_engine(self) -> None:
        """Compile the kernels into numba's on-disk cache in a child process (compiling
        holds the GIL for half a minute; the run goes on meanwhile), then load them here."""
        batch = self.sim.B > 1
        if batch in self._warming:
            return
        problem = self.sim.problem
        state = self.warming[batch] = Warming(batch=batch, started=self._clock())

        def work() -> None:
            state.compiling = not compiled.in_cache(batch)
            child = subprocess.run(
                [sys.executable, "-c", f"from rollobs_app.scenario import warm_engine; warm_engine(batch={batch})"],
                capture_output=True,
                text=True,
            )
            if child.returncode != 0:
                state.failed, state.ended = "the compiled engine did not compile", self._clock()
                self.notices.put(
                    (
                        "Compiled engine unavailable",
                        "the run stays on NumPy: " + (child.stderr.strip().splitlines() or ["no output"])[-1],
                        "yellow",
                    )
                )
                return
            Simulation(problem, engine="numba")  # loads the kernels from the cache: a fraction of a second
            state.ended = self._clock()
            self._engine_ready[batch].set()

        self._warming[batch] = threading.Thread(target=work, name="rollobs-compile", daemon=True)
        self._warming[batch].start()

    def clock(self) -> float:
        """The time on this run's clock (``Warming``'s times are of it)."""
        return self._clock()

    def _retune(self, problem) -> None:
        """The run on ``problem`` from now, and the engine it asks for chosen again (an
        observer with a model of its own runs on NumPy: ``Problem.not_compiled``)."""
        self.sim.retune(problem)
        self._engine = compiled.choose(problem.engine, problem)

    def _engine_coming(self) -> bool:
        """The compiled engine is being compiled or loaded for this run, which steps on
        NumPy meanwhile. (Loading it from the cache takes 0.3 s beside a paused run, and
        3–12 s beside one stepping on NumPy at full pace, which holds the GIL.)"""
        state = self.warming.get(self.sim.B > 1)
        return state is not None and state.ended is None and self.sim.engine != self._engine

    def engine_note(self) -> str:
        """While the run waits on NumPy for the compiled engine to compile: the status
        line's words for it (``Warming.note``), else ""."""
        state = self.warming.get(self.sim.B > 1)
        if state is None or self.sim.engine == self._engine:
            return ""
        return state.note(self._clock())

    def _anchor(self) -> None:
        self._anchor_wall = self._clock()
        self._anchor_n = self.sim.n

    def _due(self) -> int:
        """Steps the simulation is behind the wall clock at the requested speed."""
        now = self._clock()
        target = self._anchor_n + (now - self._anchor_wall) * self.speed / self.sim.h
        due = int(target) - self.sim.n
        max_lag = MAX_LAG * self.speed / self.sim.h
        if due > max_lag:  # cannot keep up: run flat out, do not pile up a debt
            self._anchor_wall = now - max_lag * self.sim.h / self.speed
            self._anchor_n = self.sim.n
            due = int(max_lag)
        return due

    def _advance(self, steps: int, deadline: float) -> None:
        """Up to ``steps`` steps through the driver, until the wall-clock deadline (so
        that commands are never kept waiting long)."""
        began = time.perf_counter()
        ok = self.driver.advance(steps, deadline=deadline)
        self._rtf.append((self._clock(), self.sim.t))
        self._dirty = True  # time moved, if no plotted row did
        if not ok:
            self._diverged()
        elif self._engine_coming():  # leave the cores (compiling) or the GIL (loading) to it most of the time
            self._stop.wait((time.perf_counter() - began) * (1.0 - COMPILING_DUTY) / COMPILING_DUTY)

    def _take(self, sample: dict) -> None:
        """The plot sink: a sample every ``plot_every`` steps into the ring."""
        lay = self.layout
        row = lay.row_of(sample)
        if self._known is None:  # the columns this run has (on a log, no truth)
            self._known = frozen(~np.isnan(row))
        if not np.all(np.isfinite(row[self._known])):
            return
        self.ring.append(row)
        if self.variant_ring.buf.shape[1]:  # members 1… of the batch: the observer variants
            self.variant_ring.append(np.column_stack([sample["theta_hat"][1:], _off(sample)[1:]]).ravel())
            self.variant_rows.append(
                np.concatenate([lay.row_of(sample, b)[lay.variant_idx] for b in range(1, self.sim.B)])
            )
        z_hat = sample["z_hat"][0]
        self._profiles = (sample["z"][0] if "z" in sample else np.full_like(z_hat, np.nan), z_hat)
        if (self.ring.n - 1) % self._history_every == 0:
            self.history.append(row[lay.pin_idx])
        if lay.pose and self.ring.n % self._path_every == 0:
            self.path.append(row[lay.idx("pose")])
        if self.log is None:
            self.conv.update(row[0], row[lay.idx("theta")], row[lay.idx("theta_hat")])
        elif (self.ring.n - 1) % self._checkpoint_every == 0 and self.ring.n not in self._checkpoints:
            self._checkpoints[self.ring.n] = _Checkpoint(
                self.sim.checkpoint(), self.history.n, self._profiles, self.scenario, len(self.events)
            )

    # --- a measurement log (the simulation thread) ---------------------------------------
    def _problem(self, scenario: Scenario):
        """The scenario's problem, with its observer variants beside the main observer (a
        batch on one plant), on the log if there is one (each member reads it)."""
        problem = observers(scenario)
        return problem if self.log is None else problem.on_log(self.log.measured)

    def _at_end(self) -> bool:
        return self._end_n is not None and self.sim.n >= self._end_n

    # --- a scripted run (``play``, ``until``; the simulation thread) -----------------------
    def _until(self, t: float | None) -> None:
        if self.log is None:  # a log ends where it ends
            self._end_n = None if t is None else max(self.sim.n, round(t / self.sim.h))

    def _room(self, steps: int, ahead: bool = True) -> int:
        """``steps`` cut at the run's end (a log's, a lecture step's), at its next
        scripted edit and (``ahead``) on a log at the next edit of its timeline."""
        if self._end_n is not None:
            steps = min(steps, self._end_n - self.sim.n)
        if self._script:
            steps = min(steps, self._script[0].step - self.sim.n)
        if self._ahead and ahead:
            steps = min(steps, self._ahead[0].step - self.sim.n)
        return steps

    def _scripted(self) -> None:
        """The scripted edits due at this step, applied as one (the controls follow)."""
        due = []
        while self._script and self._script[0].step <= self.sim.n:
            ev = self._script.pop(0)
            due.append((ev.key, ev.value))
        if due:
            self.follows += 1
            self._apply_edits(due)
            self._edited_at = self.ring.n

    def _seek(self, t: float) -> None:
        """Back to the newest checkpoint at or before ``t`` (or ahead to it, if the run
        was there before), then flat out to ``t``."""
        if self.log is None:
            return
        n = int(np.clip(round(t / self.sim.h), 0, self._end_n))
        before = [k for k, cp in self._checkpoints.items() if cp.sim["n"] <= n]
        best = max(before, key=lambda k: self._checkpoints[k].sim["n"], default=None)
        if best is not None and (n < self.sim.n or self._checkpoints[best].sim["n"] > self.sim.n):
            self._restore(best)
        self._target = n if n > self.sim.n else None

    def _restore(self, rows: int) -> None:
        """The run as it was when the ring held ``rows`` rows (a checkpoint's). The edits
        made after it lie ahead again: the run re-applies them at their steps, so that
        what came after them (the later checkpoints, the ring's rows) still holds."""
        cp = self._checkpoints[rows]
        timeline = self.edits
        self._ahead = timeline[cp.n_events :]
        self.sim.restore(cp.sim)
        self.ring.rewind(rows)
        if self.variant_ring.buf.shape[1]:  # the variants' rows, beside the ring's
            self.variant_ring.rewind(rows)
            self.variant_rows.rewind(rows)
        self.history.rewind(cp.history_rows)
        self.path.clear()
        self._profiles = cp.profiles
        if cp.scenario is not self.scenario:
            self.follows += 1  # the controls show the settings of that time
        self.scenario, self.events = cp.scenario, timeline[: cp.n_events]
        self._anchor()
        self._replay()  # an edit at the checkpoint's own step

    def _replay(self) -> None:
        """On a log: the edits of its timeline due at this step, applied as one retune
        (the controls follow), as ``core.driver.run`` applies a recording's events."""
        due = []
        while self._ahead and self._ahead[0].step <= self.sim.n:
            due.append(self._ahead.pop(0))
        if not due:
            return
        sc, kept = self.scenario, []
        for ev in due:
            try:
                new = sc.edit(ev.key, ev.value)
                self._problem(new)
            except (ScenarioError, ValueError) as e:  # no longer valid on the settings of its time
                self.notices.put(("Edit dropped", f"{ev.key} at t = {ev.t:.2f} s: {e}", "yellow"))
                continue
            sc = new
            kept.append(ev)
        self._retune(self._problem(sc))
        self.scenario = sc
        self.events.extend(kept)
        self.follows += 1
        self._edited_at = self.ring.n
        self._dirty = True

    def _rerun(self, applied: list[Event], names: str, why: str) -> None:
        """On a log: run it again from its start with the edits ``applied`` from t = 0 and
        the timeline's others at their times, flat out back to where the run was."""
        changes: dict[str, Any] = {}
        for ev in applied:
            changes.pop(ev.key, None)
            changes[ev.key] = ev.value
        # a key set from the start holds for the whole log: the timeline's edits of it go
        timeline = [ev for ev in self.edits if ev.key not in changes]
        start = self.start_scenario
        try:
            start = start.edits(changes)
            self._problem(start)
        except (ScenarioError, ValueError) as e:
            self.notices.put(("Setting rejected", f"{names}: {e}", "yellow"))
            self.rejections += 1
            self._publish()
            return
        t_back = self.sim.t
        self._load(self.loaded, self.name, settings=start)
        h = self.sim.h  # (a new grid: the edits keep their times)
        self._ahead = [dataclasses.replace(ev, step=round(ev.t / h)) for ev in timeline]
        self._replay()
        back = min(round(t_back / h), self._end_n)
        self._target = back if back > self.sim.n else None
        self.follows += 1
        self.notices.put(
            (
                "Re-run",
                f"{names} {why}: the log runs again from t = 0, flat out back to t = {t_back:.2f} s"
                + (f", with its {len(timeline)} edit{'s' * (len(timeline) > 1)} at their times" if timeline else ""),
                "blue",
            )
        )

    def _forget_edits(self) -> None:
        """Drop the timeline's edits after now; what the run held after now no longer holds."""
        if self.log is None:
            return
        n, self._ahead = len(self._ahead), []
        self._forget_after(self.ring.n)
        at = f"t = {self.sim.t:.2f} s"
        said = f"{n} edit{'s' * (n != 1)} after {at} forgotten: the run goes on with the settings in force"
        self.notices.put(("Edits forgotten", said, "blue") if n else ("No edits ahead", f"none after {at}", "blue"))
        self._dirty = True

    def _forget_after(self, rows: int) -> None:
        """Drop the checkpoints taken after ring row ``rows`` (the run changed there)."""
        self._checkpoints = {k: cp for k, cp in self._checkpoints.items() if k <= rows}

    def _diverged(self) -> None:
        self.running = False
        self._paused_by_divergence = True  # a reset resumes: the user did not ask for the pause
        msg = self.sim.message or f"diverged at t = {self.sim.t:.3f} s"
        self.notices.put(
            ("Simulation diverged — paused", f"{msg}. Lower the gain you just changed, or press Reset.", "red")
        )
        if self._writer is not None:
            self._writer.set_status("diverged")

    def _drain(self, timeout: float) -> None:
        """Carry out every queued command; edits queued one after another become one
        retune (``_apply_edits`` of them all)."""
        try:
            cmd = self._q.get(timeout=timeout) if timeout > 0 else self._q.get_nowait()
        except queue.Empty:
            return
        edits: list[tuple[str, Any]] = []
        while True:
            command, args = cmd
            if command is _EDIT:
                key, value, follow = args
                edits.append((key, value))
                self.follows += follow
            else:
                if edits:
                    self._apply_edits(edits)
                    edits = []
                command(self, *args)
            try:
                cmd = self._q.get_nowait()
            except queue.Empty:
                break
        if edits:
            self._apply_edits(edits)
            self._edited_at = self.ring.n
        self._dirty = True

    # --- commands, on the simulation thread (what the public commands queue) ------------
    def _run_now(self) -> None:
        if self._at_end():  # a log played to its end plays again from its start
            self._seek(0.0)
            if self.log is None:  # a live run stopped at its end (``until``) goes on
                self._end_n = None
        if self.sim.status == "running":
            self.running = True
            self._anchor()
        else:
            self.notices.put(("Cannot run", "The simulation diverged: press Reset.", "yellow"))

    def _pause_now(self) -> None:
        self.running = self._paused_by_divergence = False

    def _step_now(self, steps: int | None) -> None:
        self.running = False
        if self.sim.status == "running":
            self._scripted()
            self._replay()
            n_end = self.sim.n + self._room(steps or self.plot_every, ahead=False)
            while self.sim.n < n_end and self.sim.status == "running":
                self._advance(self._room(n_end - self.sim.n), deadline=math.inf)
                self._replay()
            self._scripted()

    def _reset_now(self) -> None:
        self._load(self.loaded, self.name)

    def _restart_now(self) -> None:
        self._load(self.loaded, self.name, settings=self.scenario)

    def _play_now(self, scenario: Scenario, name: str, events: tuple, until: float | None) -> None:
        self._load(scenario, name)
        self._script = sorted(events, key=lambda ev: ev.step)
        self._until(until)

    def _speed_now(self, speed: float) -> None:
        self.speed = float(np.clip(speed, *SPEEDS))
        self._anchor()

    def _window_now(self, seconds: float) -> None:
        self.window_seconds = float(np.clip(seconds, 1.0, MAX_WINDOW))

    def _record_now(self, on: bool) -> None:
        if on and self.log is not None:
            self.notices.put(
                (
                    "Not recorded",
                    "A run on a measurement log is not recorded: `rollobs estimate LOG --rrd FILE` records it.",
                    "yellow",
                )
            )
        else:
            self._set_recording(on)

    def _log_now(self, log: Log | None) -> None:
        self.log = log
        self._load(self.loaded, self.name, settings=self.scenario)

    def _from_start_now(self, on: bool) -> None:
        self.from_start = on

    def _apply_edits(self, edits: list[tuple[str, Any]]) -> None:
        sc, applied, restart = self.scenario, [], False
        last: dict[str, Any] = {}
        for key, value in edits:  # a slider drag sends many values: keep the newest per key
            last.pop(key, None)
            last[key] = value
        for key, value in last.items():
            if self.log is not None and key.startswith(NOT_ON_A_LOG):
                self.notices.put(
                    (
                        "Not on a log",
                        f"{key}: the log holds what the plant did; only the "
                        "vehicle, the observer and the numerics apply",
                        "yellow",
                    )
                )
                self.rejections += 1
                continue
            try:
                new = sc.edit(key, value, t=self.sim.t if key.startswith("friction.") else None)
                self._problem(new)  # the checks that need the whole problem (Hurwitz, CFL)
            except (ScenarioError, ValueError) as e:
                self.notices.put(("Setting rejected", f"{key}: {e}", "yellow"))
                self.rejections += 1
                continue
            sc = new
            applied.append(Event(self.sim.t, self.sim.n, key, value))
            restart |= key.split(".")[0] in RESTART_SECTIONS
        # a variant more or fewer is a batch of another size: a new run (a rename or new gains are not)
        resized = len(sc.observer.variant) != len(self.scenario.observer.variant)
        if not applied:
            self._publish()  # let the UI put rejected controls back
            return
        if restart or resized or (self.log is not None and self.from_start):
            names = ", ".join(e.key for e in applied)
            why = "changes the grid" if restart else "changes the observers" if resized else "re-runs the log"
            if self.log is not None:
                self._rerun(applied, names, why)
                return
            self.notices.put(("Restarted", f"{names} {why}: the run restarts from t = 0.", "blue"))
            self._load(self.loaded, self.name, settings=sc)
            return
        self.scenario = sc
        self._retune(self._problem(sc))
        if self.log is not None:
            self._forget_after(self.ring.n)
        self.events.extend(applied)
        if self._writer is not None:
            for ev in applied:
                self._writer.event(ev)

    def _load(self, loaded: Scenario, name: str, settings: Scenario | None = None) -> None:
        """A fresh run at t = 0: the scenario as loaded (``reset``) or with the current
        ``settings`` (restart). A recording in progress ends and a new one starts."""
        scenario = settings or loaded
        recording = self._writer is not None and self.log is None
        self._close_writer()  # the old run's recording ends with it
        problem = self._problem(scenario)
        self._engine = compiled.choose(problem.engine, problem)  # the engine asked for
        # until the compiled engine is ready (compiling in a child process, the first time
        # ever), step on NumPy; ``_switch_engine`` moves over at a step boundary
        ready = self._engine == "numpy" or compiled.is_compiled(batch=problem.batch > 1)
        self.sim = Simulation(problem, engine=self._engine if ready else "numpy")
        if not ready:
            self._warm_engine()
        if self._paused_by_divergence:
            self.running, self._paused_by_divergence = True, False
        self.loaded, self.scenario, self.name = loaded, scenario, name
        self.start_scenario = scenario  # this run's t = 0; self.events lead to self.scenario
        self.events: list[Event] = []
        h = self.sim.h
        self.plot_every = max(1, round(1.0 / (PLOT_RATE * h)))
        rate = 1.0 / (self.plot_every * h)
        # on a log: all of it, so that a seek back finds its rows (it never wraps)
        seconds = MAX_WINDOW if self.log is None else self.log.measured.duration
        lay = self.layout = layout(scenario.model.model)
        self.ring = Ring(math.ceil(seconds * rate - 1e-9) + 1, len(lay.columns))
        # beside ring, row for row: each variant's θ̂ and how far it is off
        self.variant_ring = Ring(self.ring.capacity, (lay.nz + 1) * (self.sim.B - 1))
        # and each variant's own columns (``Layout.variant_columns``), for the CSV of the window
        self.variant_rows = Ring(self.ring.capacity, len(lay.variant_columns) * (self.sim.B - 1))
        self._path_every = max(1, round(rate / 20.0))  # 20 path points per simulated second
        self._history_every = max(1, round(rate / HISTORY_RATE))
        seconds = HISTORY_SECONDS if self.log is None else self.log.measured.duration
        self.history = Ring(math.ceil(seconds * HISTORY_RATE - 1e-9) + 1, len(lay.pin_columns))
        if self.log is not None:
            self._end_n: int | None = int(self.log.measured.duration / h + 1e-9)
        else:
            self._end_n = scenario.steps if self.stop_at_end else None
        self._script: list[Event] = []  # timed edits still to come (``play``), by step
        self._ahead: list[Event] = []  # on a log: its edits after now, applied as the run reaches them
        self._target: int | None = None  # a seek's step, until reached
        self._known: np.ndarray | None = None  # the ring columns this run has
        self._checkpoints: dict[int, _Checkpoint] = {}  # ring rows → the run then
        if self.log is not None:
            spacing = max(CHECKPOINT_SECONDS, self.log.measured.duration / MAX_CHECKPOINTS)
            self._checkpoint_every = max(1, round(spacing * rate))
        self.path = collections.deque(maxlen=int(PATH_SECONDS * 20) + 1)
        self.conv = Convergence()
        self._rtf: collections.deque = collections.deque(maxlen=4000)
        self._run_id += 1
        self.driver = Driver(self.sim, sinks=[_Sink(self.plot_every, self._take)])
        self.driver.emit(force=True)
        self._anchor()
        self._dirty = True
        if recording:
            self._open_writer()

    # what a fork copies, beside the simulation's checkpoint (``fork``)
    _FORKED = (
        *("loaded", "scenario", "start_scenario", "name", "events", "_script", "_end_n", "_known"),
        *("ring", "variant_ring", "variant_rows", "history", "path", "conv", "_profiles"),
    )

    def _fork_state(self) -> dict:
        if self.log is not None:
            raise ValueError("a run on a measurement log is not forked")
        forked = {k: copy.deepcopy(getattr(self, k)) for k in self._FORKED}
        return dict(sim=self.sim.checkpoint(), running=self.running, **forked)

    def _adopt(self, state: dict) -> None:
        """This (new, not started) run becomes the forked one (``fork``)."""
        self._load(state["loaded"], state["name"], settings=state["scenario"])
        self.sim.restore(state["sim"])
        for k in self._FORKED:
            setattr(self, k, state[k])
        self._anchor()
        self._publish()

    # --- recording ------------------------------------------------------------------
    def _set_recording(self, on: bool) -> None:
        if on and self._writer is None:
            self._open_writer()
        elif not on and self._writer is not None:
            self._close_writer()

    def _open_writer(self) -> None:
        stamp = time.strftime("%Y%m%d-%H%M%S")
        self._record_dir.mkdir(parents=True, exist_ok=True)
        path = self._record_dir / f"{self.name}-{stamp}-{self._run_id}.rrd"
        # the file starts from this run's t = 0 scenario plus every change so far,
        # so it re-simulates even when recording starts mid-run
        try:
            writer = self._writer_factory(
                path, self.start_scenario, batch_frames=RECORD_BATCH, batch_seconds=RECORD_SECONDS
            )
            for ev in self.events:
                writer.event(ev)
        except Exception as e:
            self.notices.put(("Recording failed", f"{type(e).__name__}: {e}", "red"))
            return
        self._writer, self._recording_path = writer, str(path)
        self.driver.sinks.append(writer)
        self.driver.emit(sinks=[writer])  # this step's frame, if one is due

    def _close_writer(self) -> None:
        w, self._writer = self._writer, None
        if w is None:
            return
        self.driver.sinks.remove(w)
        try:
            w.close()
            self.last_recording = self._recording_path
        except Exception as e:
            self.notices.put(("Recording failed", f"{type(e).__name__}: {e}", "red"))
        self._recording_path = None

    # --- publication -------------------------------------------------------------------
    def _publish(self) -> None:
        k = int(round(self.window_seconds / (self.plot_every * self.sim.h))) + 1
        rows = min(k, len(self.ring))
        window = self.ring.last(rows, decimation(rows))
        variants = tuple(v.name for v in self.scenario.observer.variant) if self.sim.B > 1 else ()
        row = self.ring.buf[(self.ring.n - 1) % self.ring.capacity].copy()
        z, z_hat = self._profiles
        self._version += 1
        log = self.log
        status = "finished" if self._at_end() and self.sim.status == "running" else self.sim.status
        self.latest_at = self._clock()
        self.latest = Snapshot(
            version=self._version,
            mode="live" if log is None else "log",
            t=self.sim.t,
            status=status,
            message=self.sim.message,
            running=self.running and self.sim.status == "running",
            speed=self.speed,
            rtf=self._measured_rtf(),
            window=frozen(window),
            window_seconds=self.window_seconds,
            xi=frozen(np.asarray(self.sim.problem.xi_out)),
            z=frozen(np.array(z)),
            z_hat=frozen(np.array(z_hat)),
            row=frozen(row),
            path=frozen(np.array(self.path) if self.path else np.zeros((0, 3))),
            scenario=self.scenario,
            scenario_name=self.name,
            t_change=self.conv.t_change,
            t_converged=self.conv.t_converged,
            recording=self._recording_path,
            last_recording=self.last_recording,
            run_id=self._run_id,
            engine=self.sim.engine,
            engine_note=self.engine_note(),
            follows=self.follows,
            log=None if log is None else log.path.name,
            t_end=None if self._end_n is None else self._end_n * self.sim.h,
            from_start=self.from_start,
            truth=log is None,
            known=self._known,
            variants=variants,
            variant_window=frozen(self.variant_ring.last(rows, decimation(rows))) if variants else None,
            edits=tuple(self.edits) if log is not None else (),
            edits_ahead=len(self._ahead),
            log_samples=0 if log is None else len(log.measured.t),
            log_rate=0.0 if log is None else float(1.0 / np.median(np.diff(log.measured.t))),
        )
        self._dirty = False
        self._edited_at = None
        self.published.set()

    def _measured_rtf(self) -> float:
        if not self.running or len(self._rtf) < 2:
            return 0.0
        now = self._clock()
        while len(self._rtf) > 2 and now - self._rtf[0][0] > 1.0:
            self._rtf.popleft()
        (w0, t0), (w1, t1) = self._rtf[0], self._rtf[-1]
        if now - w1 > 0.5:  # stalled
            return 0.0
        return (t1 - t0) / (now - w0) if now > w0 else 0.0

    # --- reads on the simulation thread (through ``request``) ---------------------------
    def pin_rows(self) -> tuple[np.ndarray, float | None, Scenario, int]:
        """The run so far in ``Layout.pin_columns`` (the history, then the ring's last
        ``MAX_WINDOW`` s at full rate), its last friction change, its t = 0 scenario and
        the number of changes since."""
        fine = self.ring.last(len(self.ring))[:, self.layout.pin_idx]
        coarse = self.history.last(len(self.history))
        if len(fine):
            coarse = coarse[coarse[:, 0] < fine[0, 0]]
        return np.concatenate([coarse, fine]), self.conv.t_change, self.start_scenario, len(self.events)

    def ring_rows(self) -> tuple[np.ndarray, np.ndarray]:
        """Every row the ring holds (``Layout.columns``; the last ``MAX_WINDOW`` s at full
        rate) and the variants' rows beside them (θ̂ and ‖(X̃, z̃)‖ each): a lecture step's run."""
        return self.ring.last(len(self.ring)), self.variant_ring.last(len(self.variant_ring))

    def window_table(self) -> tuple[tuple[str, ...], np.ndarray]:
        """Full-resolution rows of the current plot window (for the CSV export): the
        ``Layout.columns``, then each observer variant's own (``variant_columns``) suffixed
        ``__<its name>`` as ``rollobs run --export`` writes them."""
        k = int(round(self.window_seconds / (self.plot_every * self.sim.h))) + 1
        rows = self.ring.last(min(k, len(self.ring)))
        names = [v.name for v in self.scenario.observer.variant] if self.sim.B > 1 else []
        lay = self.layout
        if not names:
            return lay.columns, rows
        extra = self.variant_rows.last(min(k, len(self.variant_rows)))
        cols = (*lay.columns, *(f"{c}__{column_suffix(n)}" for n in names for c in lay.variant_columns))
        return cols, np.hstack([rows, extra])

    def record_log(self, path: str | Path) -> Path:
        """On a log: its re-estimation recorded to ``path`` as ``rollobs estimate LOG --rrd``
        records it (no truth), from its start with the settings of this run's t = 0 and
        the edits of its timeline at their steps (``core.driver.run``'s events). Runs on
        the caller's thread; ``ValueError`` without a log."""
        start, events, log, engine = self.request(lambda r: (r.start_scenario, list(r.edits), r.log, r.sim.engine))
        if log is None:
            raise ValueError("not on a measurement log")
        sim = Simulation(observers(start).on_log(log.measured), engine=engine)  # the engine this run is on
        state = {"scenario": start}

        def apply(ev: Event) -> None:
            state["scenario"] = state["scenario"].edit(ev.key, ev.value)
            sim.retune(observers(state["scenario"]).on_log(log.measured))

        path = Path(path)
        with self._writer_factory(path, start, truth=False) as writer:
            for ev in events:
                writer.event(ev)
            run_driver(sim, log.measured.duration, sinks=[writer], events=events, apply_event=apply)
        return path


@dataclasses.dataclass(frozen=True, slots=True)
class _Checkpoint:
    """A run on a log as it was at one ring row: ``Simulation.checkpoint``, the history's
    rows, the profiles shown, the settings and the number of edits then."""

    sim: dict
    history_rows: int
    profiles: tuple
    scenario: Scenario
    n_events: int


class _Sink:
    """A driver sink that calls ``handle`` every ``every`` steps."""

    def __init__(self, every: int, handle: Callable[[dict], None]) -> None:
        self.every, self.handle = every, handle


def _try(fn, arg):
    try:
        return True, fn(arg)
    except Exception as e:  # handed back to the caller's thread
        return False, e
