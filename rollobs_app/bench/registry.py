"""The bench's shared pieces: the section registry (``section``, ``SECTIONS``), the
``Table`` a section returns, and the timing (``Context.timed``, ``Timing``,
``repeats_for``). Imports nothing else of the bench: every section module imports it.
"""

from __future__ import annotations

import dataclasses
import statistics
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

QUICK_DURATION = 0.2  # [s] of the paper run in --quick


# --- the registry ----------------------------------------------------------------------------
@dataclasses.dataclass(slots=True, kw_only=True)
class Table:
    key: str
    title: str
    columns: list[str]
    rows: list[dict[str, Any]]
    notes: list[str] = dataclasses.field(default_factory=list)

    def to_json(self) -> dict:
        return dict(key=self.key, title=self.title, columns=self.columns, rows=self.rows, notes=self.notes)


@dataclasses.dataclass(slots=True)
class Section:
    name: str
    order: int
    func: Callable[[Context], Table | list[Table]]


SECTIONS: dict[str, Section] = {}  # name -> Section, filled by ``section`` as the section modules are imported


def section(name: str, order: int = 50):
    """Register ``func(ctx) -> Table | list[Table]`` as the bench section ``name``."""

    def deco(func):
        SECTIONS[name] = Section(name, order, func)
        return func

    return deco


# --- timing ----------------------------------------------------------------------------------
@dataclasses.dataclass(slots=True)
class Timing:
    runs: list[float]  # wall [s]
    cpu: list[float] = dataclasses.field(default_factory=list)  # CPU time of this process (+ children) [s]

    @property
    def median(self) -> float:
        return statistics.median(self.runs)

    @property
    def cpu_median(self) -> float | None:
        return statistics.median(self.cpu) if self.cpu else None

    @property
    def n(self) -> int:
        return len(self.runs)

    def spread(self, fmt: str = "{:.3g}") -> str:
        return f"{fmt.format(min(self.runs))}–{fmt.format(max(self.runs))}" if self.n > 1 else "—"

    def to_json(self) -> dict:
        return dict(
            median=self.median,
            min=min(self.runs),
            max=max(self.runs),
            n=self.n,
            runs=self.runs,
            cpu_median=self.cpu_median,
            cpu=self.cpu,
        )


def repeats_for(first: float, quick: bool) -> int:
    """How many runs a row gets, from its first run's wall time: 3 if under 20 s,
    2 if under 60 s, else 1 (--quick: at most 2, under 2 s)."""
    if quick:
        return 2 if first < 2.0 else 1
    return 3 if first < 20.0 else 2 if first < 60.0 else 1


@dataclasses.dataclass(slots=True, kw_only=True)
class Context:
    quick: bool
    cache_dir: Path
    paper_scenario: Path
    log: Callable[[str], None]
    refresh_reference: bool = False
    results: dict[str, list[Table]] = dataclasses.field(default_factory=dict)

    def timed(self, fn: Callable[[], Any], label: str = "", repeats: int | None = None) -> tuple[Any, Timing]:
        """Run ``fn`` several times (``repeats_for`` its first wall time unless given);
        the first result and the Timing."""
        runs, cpu = [], []

        def once():
            c0, t0 = _cpu(), time.perf_counter()
            out = fn()
            runs.append(time.perf_counter() - t0)
            cpu.append(_cpu() - c0)
            return out

        result = once()
        n = repeats if repeats is not None else repeats_for(runs[0], self.quick)
        for _ in range(n - 1):
            once()
        tm = Timing(runs, cpu)
        if label:
            self.log(f"  {label}: {tm.median:.3g} s wall, {tm.cpu_median:.3g} s CPU (median of {tm.n})")
        return result, tm


def _cpu() -> float:
    """CPU seconds of this process and its finished children: less disturbed than wall
    time when other work shares the cores."""
    import resource

    ch = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + ch.ru_utime + ch.ru_stime
