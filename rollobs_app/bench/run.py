"""``rollobs bench``: accuracy against cost on the paper run, batched runs, recording
and the dashboard.

Prints Markdown tables (ready for docs/benchmarks.md) and, with ``--json FILE``, the same
figures machine-readable. Timings are medians of several runs; each row states the
count and the spread (min–max). Performance is shown here, never in timed unit tests.

Sections (``registry.section``) run in their ``order``, one module each:

* 10 ``accuracy`` — the default scheme and the paper's upwind scheme at several
  resolutions: max and RMS error of v_y, r, θ̂1, θ̂2 over the run on the 1 kHz
  output grid against a converged reference, wall time, real-time factor; the row
  standing for the paper's setting; the closing ratios.
* 20 ``batch`` — ``simulate_batch`` at B = 1, 8, 64, 256: wall time, cost per run.
* 30 ``recording`` — ``.rrd`` overhead on the paper run and the file's size.
* 40 ``dashboard`` — real-time factor with headless browsers (recording on),
  slider-to-plot latency.
* 50 ``cluster`` — ``rollobs sweep`` through Dask on this machine's cores against one
  process, and the per-task overhead.
* 85 ``startup`` — the compiled engine's first compilation (cold cache) for ``rollobs
  run`` and the batch kernel, the warm ``rollobs run … --export``, and the first
  ``rollobs serve`` from the page opening to the compiled engine taking over.
* 90 ``targets`` — the issue's targets, met or missed, from the figures above.

Adding a section: write a module in this folder,

    from .registry import Table, section

    @section("mine", order=50)
    def mine_rows(ctx) -> Table:
        _, tm = ctx.timed(lambda: ..., label="...")   # medians, count, spread
        return Table(key="mine", title="5. Mine", columns=[...], rows=[{...}], notes=[...])

and import it in this module (the line below that imports the sections; importing
registers them). ``ctx.quick`` asks for a cheap smoke version; ``ctx.results`` holds
the tables of earlier sections (e.g. the default row's wall time for an overhead
ratio) and ``ctx.paper_scenario`` the paper scenario's path. A section returning
several Tables may return a list.
"""

from __future__ import annotations

import datetime as _dt
import os
import platform
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from .. import __version__
from . import accuracy, batch, classroom, cluster, dashboard, logsource, recording, registry, startup, targets  # noqa: F401 — importing registers the sections
from .accuracy import VARIABLES, default_cache_dir, errors, paper_base, reference  # noqa: F401 — re-exported
from .registry import QUICK_DURATION, Context, Table, repeats_for, section  # noqa: F401 — re-exported


# --- running and printing -----------------------------------------------------------------------
def machine() -> dict:
    cpu = platform.processor() or ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        load = os.getloadavg()
    except OSError:
        load = None
    return dict(
        date=_dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M UTC"),
        cpu=cpu,
        cores=os.cpu_count(),
        python=platform.python_version(),
        numpy=np.__version__,
        platform=platform.platform(),
        loadavg_at_start=load,
        rollobs=__version__,
    )


def render(tables: list[Table]) -> str:
    out = []
    for t in tables:
        out.append(f"### {t.title}\n")
        out.append("| " + " | ".join(t.columns) + " |")
        out.append("|" + "|".join("---" for _ in t.columns) + "|")
        for r in t.rows:
            out.append(
                "| "
                + " | ".join(
                    _fmt(r.get(c)) if not isinstance(r.get(c), int) or isinstance(r.get(c), bool) else str(r.get(c))
                    for c in t.columns
                )
                + " |"
            )
        for n in t.notes:
            out.append(f"\n- {n}")
        out.append("")
    return "\n".join(out)


def _fmt(x: float | None) -> str:
    if x is None:
        return "—"
    if isinstance(x, str):
        return x
    if x == 0:
        return "0"
    return f"{x:.2e}" if abs(x) < 1e-2 or abs(x) >= 1e4 else f"{x:.3g}"


def run_bench(
    *,
    quick: bool = False,
    cache_dir: Path | None = None,
    refresh_reference: bool = False,
    only: list[str] | None = None,
    log: Callable[[str], None] | None = None,
) -> dict:
    """Run every registered section (or ``only`` those); a dict with the machine,
    the tables and the total wall time, as ``--json`` writes it."""
    from ..scenario import SCENARIO_DIR

    log = log or (lambda s: print(s, file=sys.stderr, flush=True))
    notes: list[str] = []
    ctx = Context(
        quick=quick,
        cache_dir=Path(cache_dir) if cache_dir else default_cache_dir(),
        paper_scenario=SCENARIO_DIR / "paper_mu_split.toml",
        log=log,
        refresh_reference=refresh_reference,
    )
    t0 = time.perf_counter()
    info = machine()
    tables: list[Table] = []
    for sec in sorted(registry.SECTIONS.values(), key=lambda s: s.order):
        if only and sec.name not in only:
            continue
        out = sec.func(ctx)
        out = out if isinstance(out, list) else [out]
        ctx.results[sec.name] = out
        tables += out
    return dict(machine=info, quick=quick, tables=tables, notes=notes, total_wall=time.perf_counter() - t0)


def report(result: dict) -> str:
    m = result["machine"]
    head = (
        f"## rollobs bench — {m['date']}, {m['cpu']} ({m['cores']} cores, shared), Python {m['python']}, "
        f"NumPy {m['numpy']}, rollobs {m['rollobs']}"
        + (" — --quick (smoke run, not the figures)" if result["quick"] else "")
        + "\n"
    )
    body = render(result["tables"])
    tail = "".join(f"- {n}\n" for n in result["notes"])
    load = m.get("loadavg_at_start")
    return (
        head
        + "\n"
        + body
        + "\n"
        + tail
        + (
            f"\nTotal bench wall time {result['total_wall']:.0f} s"
            + (f"; load average at start {load[0]:.2f}" if load else "")
            + ".\n"
        )
    )


# --- the JSON -----------------------------------------------------------------------------------
def to_json(result: dict) -> dict:
    return dict(result, tables=[t.to_json() for t in result["tables"]])


def _json_default(x):
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    raise TypeError(type(x).__name__)
