"""``rollobs bench`` section 90 (``targets``): the issue's targets, met or missed, from
the figures of the earlier sections, and the wall time of the whole
``rollobs run scenarios/paper_mu_split.toml --export out.csv`` command."""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from .accuracy import VARIABLES_COLS
from .registry import Context, Table, Timing, section


def _env(extra: dict | None = None) -> dict:
    env = dict(os.environ)
    root = str(Path(__file__).resolve().parents[2])  # the directory holding rollobs_app/
    env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    return env | (extra or {})


def cli_run_wall(ctx: Context, rrd: bool = False) -> Timing:
    """The whole ``rollobs run paper_mu_split.toml --export out.csv [--rrd out.rrd]``."""
    with tempfile.TemporaryDirectory() as d:
        cmd = [
            sys.executable,
            "-m",
            "rollobs_app",
            "run",
            str(ctx.paper_scenario),
            "--export",
            str(Path(d) / "out.csv"),
            "--quiet",
        ] + (["--rrd", str(Path(d) / "out.rrd")] if rrd else [])
        env = _env()

        def go():
            subprocess.run(cmd, check=True, capture_output=True, env=env)

        _, tm = ctx.timed(go, label=" ".join(cmd[3:]).replace(d, "…"), repeats=3)
    return tm


def cold_compile(ctx: Context) -> tuple[float, bool]:
    """``rollobs run paper_mu_split`` with an empty numba cache: wall time, and whether it
    said ``compiling (first run only)…``."""
    with tempfile.TemporaryDirectory() as d:
        cmd = [sys.executable, "-m", "rollobs_app", "run", str(ctx.paper_scenario), "--quiet"]
        t0 = time.perf_counter()
        r = subprocess.run(cmd, check=True, capture_output=True, text=True, env=_env({"NUMBA_CACHE_DIR": d}))
        return time.perf_counter() - t0, "compiling (first run only)…" in r.stderr


def sweep_size(quick: bool) -> int:
    """The variations of the sweep row: 16 × 16 (--quick: 4 × 4, a smoke run)."""
    return 4 if quick else 16


def sweep_batch(ctx: Context) -> Timing:
    """``sweep`` of ``sweep_size``² variations of the 2 s paper run (--quick: 0.2 s), one
    batch, in this process; median of 3 (--quick: ``repeats_for``)."""
    from ..sweep import parse_vary, sweep
    from .accuracy import paper_base

    n = sweep_size(ctx.quick)
    base = paper_base(ctx).edit("run.duration", 0.2 if ctx.quick else 2.0)
    varies = [parse_vary(f"observer.Gamma=2000:20000:log:{n}"), parse_vary(f"observer.rho=5:80:log:{n}")]
    _, tm = ctx.timed(
        lambda: sweep(base, varies, batch_size=n * n),
        label=f"sweep of {n * n} variations",
        repeats=None if ctx.quick else 3,
    )
    return tm


def _row(figure: str, target: str, measured: str, met: bool, why: str = "") -> dict:
    return {"figure": figure, "target": target, "measured": measured, "met": "yes" if met else f"NO{why}"}


@section("targets", order=90)
def targets(ctx: Context) -> Table:
    rows = []
    acc = {t.key: t for t in ctx.results.get("accuracy", [])}
    if "engines" in acc:
        e = acc["engines"].rows[0]
        x, parity = e["numba over NumPy (wall)"], e["max |numba − NumPy| / max |NumPy|"]
        rows.append(
            _row(
                "paper run in process, default numerics, numba over NumPy",
                "≥ 15× faster, equal to 1e-10",
                f"{x:.3g}× (CPU {e['numba over NumPy (CPU)']:.3g}×), equal to {parity:.2g}",
                x >= 15 and parity <= 1e-10,
            )
        )
        w = e["wall per 10 s simulated, numba [s]"]
        rows.append(
            _row(
                "paper run in process, wall per 10 s simulated",
                "≤ 0.2 s",
                f"{w:.3g} s",
                w <= 0.2,
                f" ({w / 0.2:.2g}× the target)",
            )
        )
    if not ctx.quick:
        for rrd, limit in ((False, 1.0), (True, 1.5)):
            tm = cli_run_wall(ctx, rrd)
            rows.append(
                _row(
                    "`rollobs run scenarios/paper_mu_split.toml --export out.csv"
                    + (" --rrd out.rrd" if rrd else "")
                    + "`, whole command, warm cache",
                    f"≤ {limit:g} s",
                    f"{tm.median:.3g} s wall (n={tm.n}, {tm.spread()} s), {tm.cpu_median:.3g} s CPU",
                    tm.median <= limit,
                    f" ({tm.median / limit:.2g}× the target)",
                )
                | {"timing": tm.to_json()}
            )
    tm = sweep_batch(ctx)
    rows.append(
        _row(
            f"sweep of B = {sweep_size(ctx.quick) ** 2} variations of the {0.2 if ctx.quick else 2:g} s paper run",
            "≤ 3 s",
            f"{tm.median:.3g} s (n={tm.n}, {tm.spread()} s)",
            tm.median <= 3.0,
        )
        | {"timing": tm.to_json()}
    )
    dash = {t.key: t for t in ctx.results.get("dashboard", [])}
    if "dashboard" in dash:
        for r in dash["dashboard"].rows:
            if r["browsers"] == 1 and r["asked"] == "10×":
                x = r["real-time factor"]
                rows.append(_row("dashboard, 10× asked, recording on, one browser", "≥ 9.9×", f"{x:.3g}×", x >= 9.9))
    if "accuracy_ratios" in acc:
        r = acc["accuracy_ratios"].rows[0]
        worst = min(r[c] for c in VARIABLES_COLS)
        rows.append(
            _row(
                "accuracy of the defaults over the paper's setting, worst of v_y, r, θ̂1, θ̂2",
                "≥ 100×",
                f"{worst:.3g}×",
                worst >= 100,
            )
        )
    if not ctx.quick:
        startup = [t for t in ctx.results.get("startup", []) if t.rows]
        if startup:  # measured there already (section 85), with the batch kernel and CPU
            first = startup[0].rows[0]
            wall, said = first["wall [s]"], first["announced"]
        else:
            wall, said = cold_compile(ctx)
        rows.append(
            _row(
                "first compilation, cold cache (`rollobs run paper_mu_split`, whole command)",
                "≤ 30 s, announced",
                f"{wall:.3g} s, " + ("announced" if said else "NOT announced"),
                wall <= 30 and said,
            )
        )
    return Table(
        key="targets",
        title="Targets (issue 11)",
        columns=["figure", "target", "measured", "met"],
        rows=rows,
        notes=[
            "--quick skips the command-line timings"
            if ctx.quick
            else "Commands run in a fresh interpreter (imports, numba's cache, scenario, run, CSV, summary), "
            "median of 3. The cold compilation runs with NUMBA_CACHE_DIR set to an empty folder."
        ],
    )
