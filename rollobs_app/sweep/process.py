"""Sweep tasks in worker processes of this machine at a lower CPU priority, so that a
live run beside them (the dashboard's tuning map) keeps its speed: ``sweep(...,
executor=ProcessExecutor())``. The workers run the same ``run_batch`` on the same
data as a sweep in this process, so the rows are the same; ``cancel()`` from any
thread ends the workers and makes ``run`` raise ``Cancelled``. A worker that dies
or a task that raises ends the run with a one-line ``RuntimeError``."""

from __future__ import annotations

import multiprocessing
import os
import queue
import signal
import threading
from collections.abc import Callable, Sequence

from .run import Task, run_batch

POLL = 0.05  # [s] between looks at the results, the workers and the cancel flag


class Cancelled(Exception):
    """A sweep stopped by ``ProcessExecutor.cancel``."""


def _serve(tasks, results, nice: int) -> None:
    """A worker: ``run_batch`` on each (i, task) until None; (i, ok, rows or reason)
    back, and (i, None, note) for what the engine reports (a compilation)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    os.nice(nice)
    for i, task in iter(tasks.get, None):
        try:
            results.put((i, True, run_batch(*task, report=lambda note, i=i: results.put((i, None, note)))))
        except Exception as e:  # said in the parent, in one line
            results.put((i, False, f"{type(e).__name__}: {e}"))


class ProcessExecutor:
    """``workers`` processes per ``run``, at ``nice`` CPU priority below this one;
    ``report(note)`` hears what a worker's engine reports (e.g. "compiling (first run
    only)…")."""

    def __init__(self, workers: int = 1, nice: int = 10, report: Callable[[str], None] | None = None) -> None:
        self.workers, self.nice, self.report = workers, nice, report
        self._cancel = threading.Event()

    def run(self, tasks: Sequence[Task], done: Callable[[int, list[dict]], None]) -> None:
        ctx = multiprocessing.get_context("spawn")  # never fork a process that runs threads
        todo, results = ctx.Queue(), ctx.Queue()
        for item in enumerate(tasks):
            todo.put(item)
        procs = [
            ctx.Process(target=_serve, args=(todo, results, self.nice), daemon=True)
            for _ in range(min(self.workers, len(tasks)))
        ]
        for p in procs:
            todo.put(None)
            p.start()
        try:
            left = len(tasks)
            while left:
                if self._cancel.is_set():
                    raise Cancelled(f"{left} of {len(tasks)} tasks not run")
                try:
                    i, ok, value = results.get(timeout=POLL)
                except queue.Empty:
                    if not any(p.is_alive() for p in procs):
                        codes = ", ".join(str(p.exitcode) for p in procs)
                        raise RuntimeError(f"the sweep's worker processes stopped (exit code {codes})") from None
                    continue
                if ok is None:
                    if self.report is not None:
                        self.report(value)
                    continue
                if not ok:
                    raise RuntimeError(value)
                left -= 1
                done(i, value)
        finally:
            self._cancel.clear()  # (the next run starts afresh)
            for p in procs:
                p.terminate()
                p.join()

    def cancel(self) -> None:
        """Stop a ``run`` in progress, or the next one if none is (from any thread): it
        raises ``Cancelled``. A cancel just before the run starts is not lost."""
        self._cancel.set()
