"""The comparison table of the Run tab: the figures of merit that ``rollobs sweep``
reports, one row per observer (the main one and each variant) and one for the pinned
run. An observer's row is what the sweep computes for its gains: the scenario as it is
now, with that observer alone, from t = 0 to its duration, run as one batch and
measured by ``sweep.rows.sweep_rows``. The pin's row is measured by the same function
on what the pin keeps of its run (θ, θ̂ and ‖(X̃, z̃)‖ since its t = 0: coarse, then the
last minute at the plot rate; no states). Nothing here imports viser."""

from __future__ import annotations

import math
from collections.abc import Callable
from types import SimpleNamespace

import numpy as np

from ..core.metrics import CONVERGENCE_TOL
from ..scenario import Scenario, simulate_batch
from ..sweep.rows import SWEEP_FIELDS, pad_phases, sweep_csv_bytes, sweep_rows
from .plots import Pin
from .readouts import fmt

KEY = "observer"  # the table's first column: which observer (main, a variant's name, pinned)
PINNED = "pinned"


def observer_rows(scenario: Scenario, progress: Callable[[float], None] | None = None) -> list[dict]:
    """The main observer's row and each variant's, as ``rollobs sweep`` computes them."""
    main = scenario.main
    members = [("main", main), *((v.name, s) for v, s in scenario.variants())]
    trajs = simulate_batch(main, [s for _, s in members], fields=SWEEP_FIELDS, progress=progress)
    return sweep_rows([{KEY: name} for name, _ in members], trajs, CONVERGENCE_TOL)


def pin_row(pin: Pin) -> dict:
    """The pinned run's row, from what the pin keeps (its states' error is not kept: nan)."""
    lay, t = pin.layout, pin.t
    c = {n: pin.rows[:, i] for i, n in enumerate(lay.pin_columns)}
    col = lambda key: np.column_stack([c[n] for n in lay.names(key)])  # noqa: E731
    nan = np.full((len(t), 1), math.nan)
    run = SimpleNamespace(
        t=t, status="finished", theta=col("theta"), theta_hat=col("theta_hat"), norm_err=c["norm_err"], X=nan, X_hat=nan
    )
    return sweep_rows([{KEY: PINNED}], [run], CONVERGENCE_TOL)[0]


def table(rows: list[dict]) -> list[dict]:
    """The rows with the same phase columns each (a pin of another scenario may have more)."""
    return pad_phases([dict(r) for r in rows])


def markdown(rows: list[dict], colours: dict[str, str]) -> str:
    """The table as the page shows it: per constant-θ phase the convergence time after
    its change, the RMS of ‖(X̃, z̃)‖ over the run, the final |θ̂ − θ|/|θ|."""
    phases = sorted(
        {k for r in rows for k in r if k.startswith("t_conv_since_change_")}, key=lambda k: int(k.split("_")[-1])
    )
    head = [
        "observer",
        *(f"θ̂ within 2 %, phase {k.split('_')[-1]} [s]" for k in phases),
        "RMS ‖(X̃, z̃)‖",
        "final \\|θ̂ − θ\\|/\\|θ\\|",
    ]
    out = ["| " + " | ".join(head) + " |", "|---" * len(head) + "|"]
    for r in rows:
        name = r[KEY]
        style = colours.get(name, "inherit")
        conv = ["not converged" if math.isnan(r[k]) else f"{r[k]:.2f}" for k in phases]
        out.append(
            f"| <span style='color:{style}'>**{name}**</span> | "
            + " | ".join(conv)
            + f" | {fmt(r['rms_norm_err'])} | {100 * r['theta_hat_relerr_final']:.2g} % |"
        )
    return "\n".join(out)


def csv_bytes(rows: list[dict]) -> bytes:
    """The table as ``rollobs sweep --export`` writes its rows (the observer's name first)."""
    return sweep_csv_bytes(rows, [KEY])
