"""The one stepping loop. Single runs, batches, sweeps and the live dashboard all step
a ``Simulation`` through a ``Driver`` (docs/architecture.md, "The stepping loop").

A Driver steps in chunks that end where an output is due: every ``collect.every``
steps the raw state joins the ``Collect`` that becomes the run's Trajectories; every
``sink.every`` steps each sink gets ``sink.handle(sample)`` with the derived outputs
(``Simulation.sample``). A sink is anything with those two members: the Rerun writer,
the dashboard's plot ring. Events (timed parameter changes) are applied by ``run``
before the step they name; the live dashboard applies its own between chunks.
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Callable, Iterable, Sequence
from typing import Protocol

import numpy as np

from .outputs import DERIVED_FROM, Trajectory
from .problem import Event, Problem
from .simulation import Simulation

Array = np.ndarray


class Sink(Protocol):
    every: int  # steps between samples

    def handle(self, sample: dict[str, Array]) -> None: ...


class Collect:
    """Raw samples every ``every`` steps, derived ``block`` rows at a time (vectorised,
    and the raw profiles never pile up) with the grids they were taken on: ``flush``
    before the grids change. ``fields``: only these outputs (None: all)."""

    def __init__(self, sim: Simulation, every: int, fields: Iterable[str] | None = None, block: int = 256) -> None:
        self.sim, self.every, self.block = sim, every, block
        self.fields = None if fields is None else set(fields)
        self.raw: list[dict[str, Array]] = []  # stacked blocks of raw samples, (rows, B, ...)
        self.rows = 0
        self.done: list[dict[str, Array]] = []

    def append(self, raw: dict[str, Array]) -> None:
        self.add({k: v[None] for k, v in raw.items()})

    def add(self, samples: dict[str, Array]) -> None:
        """Raw samples stacked in time, (rows, B, ...)."""
        self.raw.append(samples)
        self.rows += len(samples["t"])
        if self.rows >= self.block:
            self.flush()

    def flush(self) -> None:
        # runs of raw states, or of samples the compiled engine derived already
        for _, run_ in itertools.groupby(self.raw, key=lambda r: "z_hat_state" in r):
            blocks = list(run_)
            keys = [k for k in blocks[0] if self.fields is None or k in self.fields or k in DERIVED_FROM]
            stacked = {k: np.concatenate([r[k] for r in blocks]) for k in keys}  # (n, B, ...)
            self.done.append(self.sim.derive(stacked, self.fields))
        self.raw, self.rows = [], 0

    def trajectories(self, scenarios: Sequence | None = None, **kw) -> list[Trajectory]:
        """One Trajectory per batch member (``scenarios``: each member's, for ``.scenario``)."""
        self.flush()
        data = {k: np.concatenate([d[k] for d in self.done]) for k in self.done[0]}
        sim = self.sim
        status = "finished" if sim.status == "running" else sim.status
        return [
            Trajectory(
                t=data["t"][:, b],
                data={k: v[:, b] for k, v in data.items() if k != "t"},
                xi=np.asarray(sim.problem.xi_out),
                names=sim.problem.system.names,
                status=status,
                message=sim.message,
                **(kw if scenarios is None else dict(kw, scenario=scenarios[b])),
            )
            for b in range(sim.B)
        ]


class Driver:
    """Steps ``sim`` and hands out its outputs: to ``collect`` (if any) and the ``sinks``
    (a list the owner may change between calls, e.g. a recording switched on)."""

    def __init__(self, sim: Simulation, *, collect: Collect | None = None, sinks: Sequence[Sink] = ()) -> None:
        self.sim, self.collect, self.sinks = sim, collect, list(sinks)

    def emit(self, force: bool = False, sinks: Sequence[Sink] | None = None) -> None:
        """The sinks' outputs due at the current step (all of them, and a sample for
        ``collect``, with ``force``)."""
        n = self.sim.n
        collect = force and self.collect is not None and sinks is None
        due = [s for s in (self.sinks if sinks is None else sinks) if force or n % s.every == 0]
        if due or collect:
            sample = self.sim.sample()  # one derivation for everything: the sinks and the Trajectory agree
            if collect:
                self.collect.append(sample)
            for sink in due:
                sink.handle(sample)

    def advance(self, steps: int, *, deadline: float = math.inf, progress: Callable[[int], None] | None = None) -> bool:
        """Up to ``steps`` steps in chunks that end where a sink's output is due (``collect``
        takes its samples within a chunk, at most a block of them), and no further once
        the wall clock (``time.perf_counter``) passes ``deadline``. False once the run
        diverged (its last finite state is emitted to everything)."""
        sim, c = self.sim, self.collect
        n_end = sim.n + steps
        while sim.n < n_end:
            chunk = min([s.every - sim.n % s.every for s in self.sinks] + [n_end - sim.n])
            if c is not None:
                chunk = min(chunk, c.block * c.every - sim.n % c.every)
            ok, samples = sim.advance(chunk, c.every, c.fields) if c is not None else sim.advance(chunk, 0)
            if samples is not None:
                c.add(samples)
            if not ok:
                self.emit(force=True)
                return False
            self.emit()
            if progress is not None:
                progress(sim.n)
            if deadline < math.inf and time.perf_counter() > deadline:
                break
        return True


def run(
    sim: Simulation,
    duration: float,
    *,
    output_every: int | None = None,
    fields: Iterable[str] | None = None,
    block: int = 256,
    sinks: Sequence[Sink] = (),
    events: Sequence[Event] = (),
    apply_event: Callable[[Event], None] | None = None,
    progress: Callable[[float], None] | None = None,
    scenarios: Sequence | None = None,
    **traj_kw,
) -> list[Trajectory] | None:
    """Step ``sim`` to ``duration``. Every ``output_every`` steps a sample joins the
    returned Trajectories (one per batch member; None without ``output_every``); each
    sink gets a sample every ``sink.every`` steps. Events are applied (``apply_event``)
    before the step they name. A diverged run ends early with its last finite state."""
    n_end = round(duration / sim.h)
    collect = Collect(sim, output_every, fields, block) if output_every else None
    driver = Driver(sim, collect=collect, sinks=sinks)
    pending = sorted(events, key=lambda e: e.step)
    report = None if progress is None else (lambda n: progress(n / n_end))
    driver.emit(force=True)
    k = 0
    while sim.n < n_end:
        while k < len(pending) and pending[k].step <= sim.n:
            if collect is not None:
                collect.flush()  # samples so far are derived on the grids they were taken on
            apply_event(pending[k])
            k += 1
        stop = min(n_end, pending[k].step) if k < len(pending) else n_end
        if not driver.advance(stop - sim.n, progress=report):
            break
    if collect is None:
        return None
    return collect.trajectories(scenarios, events=list(events), **traj_kw)


def simulate(problem: Problem, duration: float, output_every: int = 1, **kw) -> Trajectory:
    """Run a ``Problem`` of the general class (B = 1) and return its Trajectory."""
    return run(Simulation(problem), duration, output_every=output_every, **kw)[0]
