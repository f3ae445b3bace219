"""Sweeps on a Dask cluster (``dask.distributed``): each batch of a sweep is one task.

``--dask local`` starts a ``LocalCluster`` on this machine (one single-threaded worker
process per core, on the loopback interface); ``--dask tcp://host:8786`` uses a running
scheduler. A task sends the scenario's TOML text and the batch's values, and returns
the batch's rows: nothing else crosses the network. Dask retries the tasks of a worker
that is lost (``RETRIES`` times on top of its own rescheduling). Every worker must run
the same rollobs version as this machine: ``check_workers`` says which does not.
"""

from __future__ import annotations

import contextlib
import importlib.metadata
import logging
import os
import signal
import threading
from collections.abc import Callable, Sequence
from typing import Any

from ..errors import UserError
from .run import run_batch

INSTALL_HINT = "pip install 'rollobs[dask]'"
RETRIES = 3  # per task, beyond Dask's own rescheduling of a lost worker's tasks
WAIT_FOR_WORKERS = 30.0  # [s] a remote scheduler gets to show a first worker
CONNECT_TIMEOUT = 10.0  # [s] to reach the scheduler at all
# Dask's nanny starts its workers with MALLOC_TRIM_THRESHOLD_=65536, which hands freed
# memory back at once: a batch's large temporaries are then faulted in again every step,
# 16 % slower here (7.5 → 8.7 s for 128 runs of 2 s). A LocalCluster's workers go without.
MALLOC_TRIM = "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_"
# one thread per worker process: the compiled engine's batch kernel would otherwise start
# as many threads as cores in every worker, and they would fight over the cores
NUMBA_THREADS = "distributed.nanny.pre-spawn-environ.NUMBA_NUM_THREADS"


def _distributed():
    try:
        import distributed
    except ImportError:
        raise UserError(f"--dask needs dask.distributed, which is not installed: {INSTALL_HINT}") from None
    return distributed


def local_version() -> str:
    return importlib.metadata.version("rollobs")


def check_workers(versions: dict[str, object], mine: str) -> None:
    """``versions``: worker address → its rollobs version, or the exception its lookup
    raised. One line naming the first worker that lacks rollobs or runs another one."""
    for worker, v in sorted(versions.items()):
        if isinstance(v, importlib.metadata.PackageNotFoundError):
            raise UserError(
                f"--dask: worker {worker} has no rollobs installed (this machine has rollobs {mine}); "
                "install the same version on every worker"
            )
        if isinstance(v, BaseException):
            raise UserError(f"--dask: worker {worker} cannot tell its rollobs version: {type(v).__name__}: {v}")
        if v != mine:
            raise UserError(
                f"--dask: worker {worker} has rollobs {v}, this machine rollobs {mine}; "
                "install the same version on every worker"
            )


def _quiet_worker() -> None:
    """In a LocalCluster's worker: a task cancelled by Ctrl-C is no warning to print."""
    logging.getLogger("distributed.worker.state_machine").setLevel(logging.ERROR)


@contextlib.contextmanager
def _workers_ignore_ctrl_c():
    """Worker processes started in the block ignore SIGINT (a spawned Python keeps an
    ignored SIGINT ignored): Ctrl-C in a terminal reaches the whole process group, and
    this process alone should act on it, cancelling the tasks and closing the cluster,
    instead of every worker dying with a traceback."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


class DaskExecutor:
    """Runs a sweep's tasks on a Dask cluster: ``address`` is ``"local"`` (a
    ``LocalCluster`` of ``n_workers``, default one per core) or a scheduler's address.
    Use as a context manager; the local cluster is closed on leaving."""

    def __init__(self, address: str, n_workers: int | None = None) -> None:
        self.address, self.n_workers = address, n_workers
        self.cluster = self.client = None

    def __enter__(self) -> DaskExecutor:
        d = _distributed()
        try:
            if self.address == "local":
                import dask

                with dask.config.set({MALLOC_TRIM: None, NUMBA_THREADS: 1}), _workers_ignore_ctrl_c():
                    self.cluster = d.LocalCluster(
                        n_workers=self.n_workers or os.cpu_count() or 1,
                        threads_per_worker=1,
                        processes=True,
                        host="127.0.0.1",
                        dashboard_address=None,
                    )
                self.client = d.Client(self.cluster)
                self.client.run(_quiet_worker)
            else:
                self.client = d.Client(self.address, timeout=f"{CONNECT_TIMEOUT:g}s")
        except OSError as e:  # no scheduler there (a timeout is an OSError too)
            self.close()
            raise UserError(f"--dask {self.address}: cannot reach the scheduler: {e}") from None
        try:
            self.client.wait_for_workers(1, timeout=WAIT_FOR_WORKERS)
        except TimeoutError:
            self.close()
            raise UserError(
                f"--dask {self.address}: the scheduler has no workers (waited {WAIT_FOR_WORKERS:g} s)"
            ) from None
        check_workers(self.client.run(importlib.metadata.version, "rollobs", on_error="return"), local_version())
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        # a worker of our own cluster still busy with a cancelled task is killed after a
        # few seconds: expected on Ctrl-C, so the nanny's warning about it is not printed
        nanny = logging.getLogger("distributed.nanny")
        level = nanny.level
        if self.cluster is not None:
            nanny.setLevel(logging.ERROR)
        try:
            for thing in (self.client, self.cluster):
                if thing is not None:
                    thing.close()
        finally:
            nanny.setLevel(level)

    def run(self, tasks: Sequence[tuple], done: Callable[[int, Any], None], fn: Callable = run_batch) -> None:
        """``fn(*task)`` of every task on the cluster (a sweep's ``run_batch`` unless told);
        ``done(i, result)`` as each finishes."""
        d = _distributed()
        futures = {self.client.submit(fn, *task, retries=RETRIES, pure=False): i for i, task in enumerate(tasks)}
        try:
            for future in d.as_completed(futures):
                done(futures[future], future.result())
        except BaseException:  # Ctrl-C (or a task's error): nothing is left running on the cluster
            self.client.cancel(list(futures))
            raise
