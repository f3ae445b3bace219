"""``rollobs bench`` section 2 (``batch``): ``simulate_batch`` at B = 1, 8, 64, 256 on
the first seconds of the paper run: wall time, CPU, cost per run, speed-up."""

from __future__ import annotations

import numpy as np

from .accuracy import paper_base
from .registry import Context, Table, section


def batch_sizes(quick: bool) -> list[int]:
    return [1, 8] if quick else [1, 8, 64, 256]


def batch_duration(quick: bool) -> float:
    return 0.2 if quick else 2.0  # the first 2 s: the initial transient and θ̂'s first convergence


@section("batch", order=20)
def batch(ctx: Context) -> Table:
    from ..scenario import simulate_batch
    from ..sweep import SWEEP_FIELDS

    base = paper_base(ctx).edit("run.duration", batch_duration(ctx.quick))
    ctx.log("batched runs")
    rows = []
    for engine in ("numba", "numpy"):
        on = base.edit("numerics.engine", engine)
        first = len(rows)
        for B in batch_sizes(ctx.quick):
            gammas = np.geomspace(2000.0, 20000.0, B) if B > 1 else np.array([5000.0])
            variations = [{"observer.Gamma": [float(g), float(g)]} for g in gammas]
            _, tm = ctx.timed(
                lambda on=on, variations=variations: simulate_batch(on, variations, fields=SWEEP_FIELDS),
                label=f"B = {B} on {engine}",
            )
            rows.append(
                {
                    "engine": "NumPy" if engine == "numpy" else "numba",
                    "B": B,
                    "wall [s]": tm.median,
                    "CPU [s]": tm.cpu_median,
                    "n": tm.n,
                    "spread [s]": tm.spread(),
                    "per run [s]": tm.median / B,
                    "timing": tm.to_json(),
                }
            )
        w1, c1 = rows[first]["wall [s]"], rows[first]["CPU [s]"]
        for r in rows[first:]:
            r["wall / wall(B=1)"] = r["wall [s]"] / w1
            r["CPU / CPU(B=1)"] = r["CPU [s]"] / c1
            r["speed-up per run"] = w1 / r["per run [s]"]
    numpy_wall = {r["B"]: r["wall [s]"] for r in rows if r["engine"] == "NumPy"}
    for r in rows:
        r["NumPy over numba"] = numpy_wall[r["B"]] / r["wall [s]"] if r["engine"] == "numba" else None
    return Table(
        key="batch",
        title="2. Batched runs (simulate_batch, one Simulation for the whole batch)",
        columns=[
            "engine",
            "B",
            "wall [s]",
            "CPU [s]",
            "n",
            "spread [s]",
            "per run [s]",
            "wall / wall(B=1)",
            "CPU / CPU(B=1)",
            "speed-up per run",
            "NumPy over numba",
        ],
        rows=rows,
        notes=[
            f"The paper run ({base.run.duration:g} s, default numerics) with Γ = γ·I, γ "
            "log-spaced 2e3 … 2e4 over the batch (B = 1: the paper's Γ); outputs X, X̂, θ, θ̂, "
            "norm_err at 1 kHz, as `rollobs sweep` keeps them. The same code runs B = 1. The "
            "compiled engine shares the members among the machine's cores; CPU counts "
            "every core."
        ],
    )
