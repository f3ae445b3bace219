"""Many measurement logs, one row each (``rollobs estimate LOGS… --summary``): here or,
as one task per log, on a Dask cluster (``cluster.DaskExecutor``). A task sends the
scenario's TOML text and the log's bytes, so a remote worker needs no shared files."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

from ..core.metrics import estimate_summary
from ..io.logs import LogError, parse_log
from ..models import files
from ..scenario import Scenario, estimate_log, loads


def log_columns(scenario: Scenario) -> tuple[str, ...]:
    """The summary's columns: θ̂_i and its spread for each of the model's patches."""
    n = len(scenario.friction.schedules)
    theta = tuple(f"{name}_{i}" for name in ("theta_hat", "spread") for i in range(1, n + 1))
    return ("log", "status", *theta, "settled_at", "pe_level", "t_end", "message")


def estimate_row(
    toml: str, name: str, data: bytes, max_gap: float, window: float, code: tuple[str, str] | None = None
) -> dict:
    """One log's row: its final θ̂, θ̂'s spread over the last ``window``, when θ̂ settled,
    the PE level and a status; "unreadable" with the reason if the log is refused.
    ``code``: the model file's (path, text), run first (as ``run.run_batch``)."""
    if code is not None:
        files.install(*code)
    scenario = loads(toml, source="the scenario")
    try:
        log = parse_log(data, name, max_gap, scenario.model.model)
    except LogError as e:
        return dict(log=name, status="unreadable", message=str(e))
    s = estimate_summary(estimate_log(scenario, log.measured), window=window, threshold=scenario.run.pe_threshold)
    return dict(
        log=name,
        status=s["status"],
        **{f"theta_hat_{i}": v for i, v in enumerate(s["theta_hat_final"], start=1)},
        **{f"spread_{i}": v for i, v in enumerate(s["spread"], start=1)},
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
    toml, code = scenario.dumps(), files.shipped(scenario.model.model)
    rows: list[dict | None] = [None] * len(paths)
    tasks, where = [], []  # the logs read, and their places in ``rows``

    def finish(i: int, row: dict) -> None:
        rows[i] = row
        if done is not None:
            done(row)

    for i, path in enumerate(paths):
        try:
            tasks.append((toml, str(path), Path(path).read_bytes(), max_gap, window, code))
            where.append(i)
        except OSError as e:
            finish(i, dict(log=str(path), status="unreadable", message=f"{path}: cannot read: {e.strerror}"))
    if executor is None:
        for i, task in zip(where, tasks):
            finish(i, estimate_row(*task))
    else:
        executor.run(tasks, lambda j, row: finish(where[j], row), fn=estimate_row)
    return rows
