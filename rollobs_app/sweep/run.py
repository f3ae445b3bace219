"""Running a sweep: the grid in batches of ``batch_size`` variations, each batch one
task (``run_batch``) that needs only the scenario's TOML text and the batch's values
and returns only its rows. Locally the tasks run one after the other in this process;
``sweep(..., executor=...)`` hands them to another engine (``cluster.DaskExecutor``),
which runs the same function on the same data, so the rows are the same to the bit.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Protocol

from ..core import compiled
from ..core.metrics import CONVERGENCE_TOL
from ..core.simulation import Simulation
from ..models import files
from ..scenario import Scenario, apply_variation, loads, problem_batch, simulate_batch
from .plan import Vary, grid
from .rows import SWEEP_FIELDS, pad_phases, sweep_rows

# (scenario TOML, keys, values of each variation, tol, the model file's (path, text) or None)
Task = tuple[str, list[str], list[tuple], float, tuple[str, str] | None]


def run_batch(
    toml: str,
    keys: Sequence[str],
    values: Sequence[tuple],
    tol: float,
    code: tuple[str, str] | None = None,
    progress: Callable[[float], None] | None = None,
    report: Callable[[str], None] | None = None,
) -> list[dict]:
    """One task: the variations ``dict(zip(keys, v))`` of the scenario ``toml``, run as one
    batch; their rows, in order. ``code``: the model file the command line named, as
    (path, text), run here first (a worker has it from the task, not from its disk)."""
    if code is not None:
        files.install(*code)
    base = loads(toml, source="the sweep's scenario")
    variations = [dict(zip(keys, v)) for v in values]
    trajs = simulate_batch(
        base, [apply_variation(base, v) for v in variations], fields=SWEEP_FIELDS, progress=progress, report=report
    )
    return sweep_rows(variations, trajs, tol)


def prepare(
    base: Scenario, varies: Sequence[Vary], batch_size: int = 256, report: Callable[[str], None] | None = None
) -> float:
    """Make the compiled engine ready for the sweep's batches before they run, in this
    process: compiled into numba's on-disk cache the first time ever (``report`` hears
    of it), which the sweep's tasks then load, here or in worker processes of this
    machine. The seconds it took if it compiled, else 0 (the sweep runs on NumPy, or
    the kernel was in the cache): a sweep's time per run leaves them out."""
    n = len(grid(varies))
    problem = problem_batch([base, base]) if min(batch_size, n) > 1 else base.problem()
    batch = problem.batch > 1
    if compiled.choose(problem.engine, problem) != "numba" or compiled.is_compiled(batch):
        return 0.0
    cold = not compiled.in_cache(batch)
    t0 = time.perf_counter()
    Simulation(problem, engine="numba", report=report)
    return time.perf_counter() - t0 if cold else 0.0


class Executor(Protocol):
    def run(self, tasks: Sequence[Task], done: Callable[[int, list[dict]], None]) -> None:
        """Run every task; ``done(i, rows)`` as task i finishes (in any order)."""


class Interrupted(Exception):
    """A sweep stopped early (Ctrl-C): ``rows`` holds the finished variations' rows in
    grid order, ``missing`` how many are not there."""

    def __init__(self, rows: list[dict], missing: int) -> None:
        super().__init__(f"{missing} variations not run")
        self.rows, self.missing = rows, missing


def sweep(
    base: Scenario,
    varies: Sequence[Vary],
    *,
    tol: float = CONVERGENCE_TOL,
    batch_size: int = 256,
    progress: Callable[[float], None] | None = None,
    executor: Executor | None = None,
    report: Callable[[str], None] | None = None,
) -> list[dict]:
    """The rows of the full grid of ``varies`` (grid order), run in batches of at most
    ``batch_size``: here (``report`` hears of a compilation), or by ``executor``. Every member is checked before
    anything runs. Ctrl-C raises ``Interrupted`` with the rows finished so far."""
    variations = grid(varies)
    for v in variations:
        apply_variation(base, v)
    keys = [v.key for v in varies]
    toml, code = base.dumps(), files.shipped(base.model.model)
    tasks: list[Task] = [
        (toml, keys, [tuple(v[k] for k in keys) for v in variations[i : i + batch_size]], tol, code)
        for i in range(0, len(variations), batch_size)
    ]
    results: dict[int, list[dict]] = {}
    n = len(variations)

    def done(i: int, rows: list[dict]) -> None:
        results[i] = rows
        if progress is not None:
            progress(sum(len(r) for r in results.values()) / n)

    try:
        if executor is None:
            for i, task in enumerate(tasks):
                first = i * batch_size

                def within(frac: float, first=first, size=len(task[2])) -> None:  # noqa: B008 - binds this task's size
                    if progress is not None:
                        progress((first + frac * size) / n)

                done(i, run_batch(*task, progress=within, report=report))
        else:
            executor.run(tasks, done)
    except KeyboardInterrupt:
        rows = [r for i in sorted(results) for r in results[i]]
        raise Interrupted(pad_phases(rows) if rows else rows, n - len(rows)) from None
    return pad_phases([r for i in range(len(tasks)) for r in results[i]])
