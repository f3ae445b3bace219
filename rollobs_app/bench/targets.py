"""``rollobs bench`` section 90 (``targets``): the issue's targets, met or missed, from
the figures of the earlier sections, and the wall time of the whole
``rollobs run scenarios/paper_mu_split.toml --export out.csv`` command."""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from pathlib import Path

from .accuracy import VARIABLES_COLS
from .registry import Context, Table, Timing, section


def cli_run_wall(ctx: Context) -> Timing:
    with tempfile.TemporaryDirectory() as d:
        cmd = [sys.executable, "-m", "rollobs_app", "run", str(ctx.paper_scenario), "--export",
               str(Path(d) / "out.csv"), "--quiet"]
        env = dict(os.environ)
        root = str(Path(__file__).resolve().parents[2])  # the directory holding rollobs_app/
        env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")

        def go():
            subprocess.run(cmd, check=True, capture_output=True, env=env)

        _, tm = ctx.timed(go, label="rollobs run paper_mu_split --export out.csv", repeats=3)
    return tm


@section("targets", order=90)
def targets(ctx: Context) -> Table:
    rows = []
    acc = {t.key: t for t in ctx.results.get("accuracy", [])}
    if "accuracy_ratios" in acc:
        r = acc["accuracy_ratios"].rows[0]
        worst = min(r[c] for c in VARIABLES_COLS)
        rows.append({"figure": "default ≥ 10× more accurate than the paper's setting (max error, per variable)",
                     "target": "≥ 10", "measured": f"min over v_y, r, θ̂1, θ̂2: {worst:.3g}",
                     "met": "yes" if worst >= 10 else "NO"})
    if not ctx.quick:
        tm = cli_run_wall(ctx)
        rows.append({"figure": "`rollobs run scenarios/paper_mu_split.toml --export out.csv` wall (whole command)",
                     "target": "≤ 2.5 s", "measured": f"{tm.median:.3g} s wall (n={tm.n}, {tm.spread()} s), "
                                                      f"{tm.cpu_median:.3g} s CPU",
                     "met": "yes" if tm.median <= 2.5 else f"NO ({tm.median / 2.5:.2g}× the target)",
                     "timing": tm.to_json()})
    bt = ctx.results.get("batch", [])
    if bt:
        b = {r["B"]: r for r in bt[0].rows}
        if 64 in b:
            x, xc = b[64]["wall / wall(B=1)"], b[64]["CPU / CPU(B=1)"]
            rows.append({"figure": "batch of 64, wall over the same code at B = 1", "target": "≤ 4",
                         "measured": f"{x:.3g} (CPU: {xc:.3g})", "met": "yes" if x <= 4 else f"NO ({x / 4:.2g}× the target)"})
    return Table(key="targets", title="Targets (issue 5)", columns=["figure", "target", "measured", "met"], rows=rows,
                 notes=["--quick skips the command-line timing" if ctx.quick else
                        "The command runs in a fresh interpreter (imports, scenario, run, CSV, summary), median of 3."])
