"""``rollobs bench``, section 3: what recording to an ``.rrd`` costs on the paper run.

Side by side in one bench run, alternating so that both see the same load on the
shared cores:

* the whole command, ``rollobs run scenarios/paper_mu_split.toml --quiet`` with and
  without ``--rrd out.rrd`` (a fresh interpreter each time: imports, run, summary);
* the run itself in this process, ``simulate_scenario`` with and without an
  ``RrdWriter`` sink (the writer's own cost, without start-up).

Medians of several runs with their spread (min–max), the overhead (recorded − plain)
against the issue's limit (25 % or 0.5 s, whichever is larger), and the file: its
size against the 5 MB limit, its growth in MB per simulated minute, and whether
``rerun rrd verify`` passes on it. ``--quick`` runs 0.2 s of the paper run, twice.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from .accuracy import paper_base
from .registry import Table, Timing, section

LIMIT_MB = 5.0
LIMIT_FRACTION, LIMIT_SECONDS = 0.25, 0.5


def repeats(quick: bool) -> tuple[int, int]:
    """(command-line pairs, in-process pairs)."""
    return (2, 2) if quick else (5, 3)


def _command(scenario: Path, rrd: Path | None) -> tuple[list[str], dict]:
    cmd = [sys.executable, "-m", "rollobs_app", "run", str(scenario), "--quiet"]
    if rrd is not None:
        cmd += ["--rrd", str(rrd)]
    env = dict(os.environ)
    root = str(Path(__file__).resolve().parents[2])  # the directory holding rollobs_app/
    env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    return cmd, env


def _pairs(ctx, plain, recorded, n: int, label: str) -> tuple[Timing, Timing]:
    """``n`` runs of each, alternating (plain first, then recorded, then plain ...)."""
    a, b = Timing([], []), Timing([], [])
    for _ in range(n):
        for fn, tm in ((plain, a), (recorded, b)):
            _, one = ctx.timed(fn, repeats=1)
            tm.runs += one.runs
            tm.cpu += one.cpu
    ctx.log(f"  {label}: plain {a.median:.3g} s, recorded {b.median:.3g} s wall (medians of {n})")
    return a, b


def _limit(plain: float) -> float:
    return max(LIMIT_FRACTION * plain, LIMIT_SECONDS)


def _verify(path: Path) -> str:
    exe = shutil.which("rerun", path=str(Path(sys.executable).parent)) or shutil.which("rerun")
    if exe is None:
        return "not checked (no `rerun` command)"
    out = subprocess.run([exe, "rrd", "verify", str(path)], capture_output=True, text=True, timeout=120)
    return "passes" if out.returncode == 0 else f"FAILS: {(out.stderr or out.stdout).strip().splitlines()[-1:]}"


@section("recording", order=30)
def recording_rows(ctx) -> list[Table]:
    from ..core.metrics import summary
    from ..io.rrd import RrdWriter, profiles, scalars
    from ..scenario import simulate_scenario

    base = paper_base(ctx)
    duration, rate = float(base.run.duration), float(base.run.record_rate)
    n_cli, n_proc = repeats(ctx.quick)
    ctx.log(f"recording on the paper run ({duration:g} s at {rate:g} Hz)")
    with tempfile.TemporaryDirectory(prefix="rollobs-bench-rec-") as d:
        d = Path(d)
        scenario = d / "paper.toml"
        scenario.write_text(base.dumps(), encoding="utf-8")
        rrd = d / "out.rrd"
        plain_cmd, env = _command(scenario, None)
        rec_cmd, _ = _command(scenario, rrd)
        cli_plain, cli_rec = _pairs(
            ctx,
            lambda: subprocess.run(plain_cmd, check=True, capture_output=True, env=env),
            lambda: subprocess.run(rec_cmd, check=True, capture_output=True, env=env),
            n_cli,
            "rollobs run, without and with --rrd",
        )
        size = rrd.stat().st_size
        verified = _verify(rrd)

        def recorded():
            with RrdWriter(d / "inproc.rrd", base) as w:
                traj = simulate_scenario(base, sinks=[w])
                w.close(summary(traj))

        RrdWriter(d / "warm.rrd", base).close()  # rerun imported once, untimed (the command rows include it)

        proc_plain, proc_rec = _pairs(
            ctx, lambda: simulate_scenario(base), recorded, n_proc, "simulate_scenario, without and with RrdWriter"
        )
    rows = []
    for what, plain, rec in (
        ("`rollobs run` (whole command)", cli_plain, cli_rec),
        ("`simulate_scenario` (in process)", proc_plain, proc_rec),
    ):
        over = rec.median - plain.median
        cpu_over = rec.cpu_median - plain.cpu_median
        for kind, tm in (("without recording", plain), ("with --rrd" if "rollobs" in what else "with RrdWriter", rec)):
            row = {
                "run": what,
                "recording": kind,
                "wall [s]": tm.median,
                "CPU [s]": tm.cpu_median,
                "n": tm.n,
                "spread [s]": tm.spread(),
                "timing": tm.to_json(),
            }
            if tm is rec:
                row.update(
                    {
                        "overhead [s]": over,
                        "overhead [%]": 100.0 * over / plain.median,
                        "CPU overhead [%]": 100.0 * cpu_over / plain.cpu_median,
                        "limit [s]": _limit(plain.median),
                        "met": "yes" if over <= _limit(plain.median) else "NO",
                    }
                )
            rows.append(row)
    mb = size / 1e6
    per_minute = mb / duration * 60.0
    cli_over = cli_rec.median - cli_plain.median
    targets = [
        {
            "figure": f"recording overhead, `rollobs run` paper run ({duration:g} s)",
            "target": f"≤ 25 % or ≤ 0.5 s, the larger (here ≤ {_limit(cli_plain.median):.3g} s)",
            "measured": f"{cli_over:+.3g} s ({100 * cli_over / cli_plain.median:+.1f} %), medians of {cli_rec.n}",
            "met": "yes" if cli_over <= _limit(cli_plain.median) else "NO",
        },
        {
            "figure": f".rrd size, {duration:g} s at {rate:g} Hz",
            "target": f"≤ {LIMIT_MB:g} MB",
            "measured": f"{mb:.3g} MB ({per_minute:.3g} MB per simulated minute)",
            "met": "yes" if mb <= LIMIT_MB else "NO",
        },
        {
            "figure": "`rerun rrd verify` on the file",
            "target": "passes",
            "measured": verified,
            "met": "yes" if verified == "passes" else "NO",
        },
    ]
    model = base.model.model
    notes = [
        f"The paper scenario ({duration:g} s simulated, recording at {rate:g} Hz: {round(duration * rate) + 1} frames "
        f"of {sum(map(len, scalars(model).values()))} scalars and {len(profiles(model))} profiles of "
        f"{base.run.profile_points} "
        "points). Plain and recorded runs alternate, so both see the same load; medians of n, spread min–max of "
        "wall. CPU includes child processes (the command rows).",
        "Overhead = recorded − plain (medians); the limit is max(25 % of plain, 0.5 s). CPU overhead: the same on "
        "CPU time, less disturbed by other work on the shared cores.",
        f"File: {size:,} bytes; growth {per_minute:.3g} MB per simulated minute at {rate:g} Hz.",
    ]
    return [
        Table(
            key="recording",
            title="3. Recording (.rrd) on the paper run",
            columns=[
                "run",
                "recording",
                "wall [s]",
                "CPU [s]",
                "n",
                "spread [s]",
                "overhead [s]",
                "overhead [%]",
                "CPU overhead [%]",
                "limit [s]",
                "met",
            ],
            rows=rows,
            notes=notes,
        ),
        Table(
            key="recording_targets",
            title="3b. Recording targets (issue 3)",
            columns=["figure", "target", "measured", "met"],
            rows=targets,
            notes=[f"size {mb:.4g} MB, {per_minute:.4g} MB/min"],
        ),
    ]
