"""Many measurement logs, one row each (``rollobs estimate LOGS… --summary``): here or,
as one task per log, on a Dask cluster (``cluster.DaskExecutor``). A task sends the
scenario's TOML text and the log's bytes, so a remote worker needs no shared files."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

from ..core.metrics import estimate_summary
from ..io.logs import LogError, parse_log
from ..scenario import Scenario, estimate_log, loads

LOG_COLUMNS = (
    "log",
    "status",
    "theta_hat_1",
    "theta_hat_2",
    "spread_1",
    "spread_2",
    "settled_at",
    "pe_level",
    "t_end",
    "message",
)


def estimate_row(toml: str, name: str, data: bytes, max_gap: float, window: float) -> dict:
    """One log's row: its final θ̂, θ̂'s spread over the last ``window``, when θ̂ settled,
    the PE level and a status; "unreadable" with the reason if the log is refused."""
    try:
        log = parse_log(data, name, max_gap)
    except LogError as e:
        return dict(log=name, status="unreadable", message=str(e))
    scenario = loads(toml, source="the scenario")
    s = estimate_summary(estimate_log(scenario, log.measured), window=window, threshold=scenario.run.pe_threshold)
    return dict(
        log=name,
        status=s["status"],
        theta_hat_1=s["theta_hat_final"][0],
        theta_hat_2=s["theta_hat_final"][1],
        spread_1=s["spread"][0],
        spread_2=s["spread"][1],
        settled_at="" if s["settled_at"] is None else s["settled_at"],
        pe_level=s["pe_level"],
        t_end=s["t_end"],
        message="; ".join([*log.notes, *([s["message"]] if s["message"] else [])]),
    )


def estimate_rows(
    scenario: Scenario,
    paths: Sequence[str],
    *,
    max_gap: float,
    window: float,
    executor=None,
    done: Callable[[dict], None] | None = None,
) -> list[dict]:
    """The rows of ``paths``, in order (``done`` hears each as it finishes): here, or one
    task per log on ``executor``. A file that cannot be read is an "unreadable" row."""
    toml = scenario.dumps()
    rows: list[dict | None] = [None] * len(paths)
    tasks, where = [], []  # the logs read, and their places in ``rows``

    def finish(i: int, row: dict) -> None:
        rows[i] = row
        if done is not None:
            done(row)

    for i, path in enumerate(paths):
        try:
            tasks.append((toml, str(path), Path(path).read_bytes(), max_gap, window))
            where.append(i)
        except OSError as e:
            finish(i, dict(log=str(path), status="unreadable", message=f"{path}: cannot read: {e.strerror}"))
    if executor is None:
        for i, task in zip(where, tasks):
            finish(i, estimate_row(*task))
    else:
        executor.run(tasks, lambda j, row: finish(where[j], row), fn=estimate_row)
    return rows
