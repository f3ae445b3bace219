"""``rollobs bench`` section 2 (``batch``): ``simulate_batch`` at B = 1, 8, 64, 256 on
the first seconds of the paper run: wall time, CPU, cost per run, speed-up; and a
single run of each bundled model side by side, its cost per step."""

from __future__ import annotations

import numpy as np

from .accuracy import paper_base
from .registry import Context, Table, Timing, section


def batch_sizes(quick: bool) -> list[int]:
    return [1, 8] if quick else [1, 8, 64, 256]


def batch_duration(quick: bool) -> float:
    return 0.2 if quick else 2.0  # the first 2 s: the initial transient and θ̂'s first convergence


# one scenario of each bundled model, for the cost of a step (``per_model``)
MODEL_SCENARIOS = ("paper_mu_split", "lugre_traction", "scalar_contact")


@section("batch", order=20)
def batch(ctx: Context) -> list[Table]:
    return [batched(ctx), per_model(ctx)]


def batched(ctx: Context) -> Table:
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


def per_model(ctx: Context) -> Table:
    """One run of each bundled model (``MODEL_SCENARIOS``) on each engine: the engine's
    steps alone (``Simulation.advance``, sampling at the scenario's output rate), the
    models taking turns, so that each sees the same load."""
    from ..core.simulation import Simulation
    from ..scenario import load, resolve

    ctx.log("one run of each model")
    duration = batch_duration(ctx.quick)
    scenarios = {name: load(resolve(name)).edit("run.duration", duration) for name in MODEL_SCENARIOS}
    rows = []
    for engine in ("numba", "numpy"):
        runs = {name: Timing([], []) for name in scenarios}
        steps = {name: round(duration / s.numerics.dt) for name, s in scenarios.items()}
        for s in scenarios.values():  # warm: the kernels loaded, each model's code paths run once
            Simulation(s.problem(), engine=engine).advance(2, 1)
        for _ in range(3 if ctx.quick or engine == "numpy" else 5):
            for name, s in scenarios.items():
                every = max(1, round(1.0 / (s.run.output_rate * s.numerics.dt)))
                sim = Simulation(s.problem(), engine=engine)
                _, tm = ctx.timed(lambda sim=sim, n=steps[name], every=every: sim.advance(n, every), repeats=1)
                runs[name].runs.append(tm.runs[0])
                runs[name].cpu.append(tm.cpu[0])
        for name, tm in runs.items():
            ctx.log(f"  {name} on {engine}: {tm.cpu_median:.3g} s CPU (median of {tm.n})")
            rows.append(
                {
                    "scenario": name,
                    "model": scenarios[name].model.name,
                    "engine": "NumPy" if engine == "numpy" else "numba",
                    "steps": steps[name],
                    "wall [s]": tm.median,
                    "CPU [s]": tm.cpu_median,
                    "n": tm.n,
                    "spread [s]": tm.spread(),
                    "CPU per step [µs]": tm.cpu_median / steps[name] * 1e6,
                    "timing": tm.to_json(),
                }
            )
    for r in rows:
        first = next(q for q in rows if q["engine"] == r["engine"])  # the vehicle's, on the same engine
        r["over the vehicle's"] = r["CPU per step [µs]"] / first["CPU per step [µs]"]
    return Table(
        key="models",
        title="2b. One run of each model, side by side (Simulation.advance, this process)",
        columns=["scenario", "model", "engine", "steps", "wall [s]", "CPU [s]", "n", "spread [s]"]
        + ["CPU per step [µs]", "over the vehicle's"],
        rows=rows,
        notes=[
            f"The first {duration:g} s of each scenario at its own numerics (Δt = 0.5 ms, m = 16 for all three), "
            "sampled at its output rate (1 kHz) as `rollobs run` samples; the stepping alone, without the "
            "Trajectory or an export. Medians of n warm runs, the models taking turns run by run; CPU of this "
            "process. The wheel's patch holds 802 stored values (λ = 80 1/s), each of the vehicle's two 354 "
            "(λ = 222 1/s)."
        ],
    )
