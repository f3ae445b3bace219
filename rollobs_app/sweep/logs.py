"""Many measurement logs, one row each (``rollobs estimate LOGS… --summary``): here or,
as one task per log, on a Dask cluster (``cluster.DaskExecutor``). A task sends the
scenario's TOML text and the log's bytes, so a remote worker needs no shared files."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

from ..core.metrics import estimate_summary
from ..io.logs import LogError, parse_log
from ..scenario import Scenario, estimate_log, loads

LOG_COLUMNS = ("log", "status", "theta_hat_1", "theta_hat_2", "spread_1", "spread_2", "settled_at", "pe_level",
               "t_end", "message")


def estimate_row(toml: str, name: str, data: bytes, max_gap: float, window: float) -> dict:
    """One log's row: its final θ̂, θ̂'s spread over the last ``window``, when θ̂ settled,
    the PE level and a status; "unreadable" with the reason if the log is refused."""
    try:
        log = parse_log(data, name, max_gap)
    except LogError as e:
        return dict(log=name, status="unreadable", message=str(e))
    s = estimate_summary(estimate_log(loads(toml, source="the scenario"), log.measured), window=window)
    return dict(log=name, status=s["status"], theta_hat_1=s["theta_hat_final"][0], theta_hat_2=s["theta_hat_final"][1],
                spread_1=s["spread"][0], spread_2=s["spread"][1],
                settled_at="" if s["settled_at"] is None else s["settled_at"], pe_level=s["pe_level"],
                t_end=s["t_end"], message="; ".join([*log.notes, *([s["message"]] if s["message"] else [])]))


def estimate_rows(scenario: Scenario, paths: Sequence[str], *, max_gap: float, window: float, executor=None,
                  done: Callable[[dict], None] | None = None) -> list[dict]:
    """The rows of ``paths``, in order (``done`` hears each as it finishes): here, or one
    task per log on ``executor``. A file that cannot be read is an "unreadable" row."""
    toml = scenario.dumps()
    tasks = []
    for path in paths:
        try:
            data = Path(path).read_bytes()
        except OSError as e:
            data = None
            reason = f"{path}: cannot read: {e.strerror}"
        tasks.append((toml, str(path), data, max_gap, window) if data is not None else reason)
    rows: list[dict | None] = [None] * len(tasks)

    def finish(i: int, row: dict) -> None:
        rows[i] = row
        if done is not None:
            done(row)

    for i, task in enumerate(tasks):
        if isinstance(task, str):
            finish(i, dict(log=str(paths[i]), status="unreadable", message=task))
    todo = [i for i, task in enumerate(tasks) if not isinstance(task, str)]
    if executor is None:
        for i in todo:
            finish(i, estimate_row(*tasks[i]))
    else:
        executor.run([tasks[i] for i in todo], lambda j, row: finish(todo[j], row), fn=estimate_row)
    return rows
