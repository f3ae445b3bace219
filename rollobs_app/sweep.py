"""Parameter sweeps: the full grid of ``--vary`` values run as batches
(``scenario.simulate_batch``), one row of figures of merit per variation.

``--vary KEY=START:STOP:log|lin:N`` gives N values of KEY, several ``--vary`` make the
full grid, and the sweep CSV has one row per variation (see ``SWEEP_COLUMNS_DOC``).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .core.metrics import CONVERGENCE_TOL, convergence_times
from .core.outputs import Trajectory
from .errors import ScenarioError
from .io.export import write_rows
from .scenario import Scenario, Variation, apply_variation, simulate_batch
from .scenario.runs import split_key


@dataclasses.dataclass(frozen=True, slots=True)
class Vary:
    """One ``--vary KEY=START:STOP:log|lin:N``."""

    key: str
    values: tuple[float, ...]


def parse_vary(text: str) -> Vary:
    """``KEY=START:STOP:log|lin:N`` → N values from START to STOP (both included),
    evenly spaced (lin) or geometrically (log, both ends > 0). N = 1 gives START."""
    key, sep, spec = text.partition("=")
    parts = spec.split(":")
    if not sep or not key.strip() or len(parts) != 4:
        raise ScenarioError(f"--vary {text}: expected KEY=START:STOP:log|lin:N")
    start_s, stop_s, kind, n_s = parts
    try:
        start, stop = float(start_s), float(stop_s)
    except ValueError:
        raise ScenarioError(f"--vary {text}: START and STOP must be numbers") from None
    if not (math.isfinite(start) and math.isfinite(stop)):
        raise ScenarioError(f"--vary {text}: START and STOP must be finite")
    try:
        n = int(n_s)
    except ValueError:
        raise ScenarioError(f"--vary {text}: N must be an integer, got {n_s!r}") from None
    if n < 1:
        raise ScenarioError(f"--vary {text}: N must be ≥ 1")
    if kind == "lin":
        values = np.linspace(start, stop, n)
    elif kind == "log":
        if start <= 0 or stop <= 0:
            raise ScenarioError(f"--vary {text}: log spacing needs START, STOP > 0")
        values = np.geomspace(start, stop, n)
    else:
        raise ScenarioError(f"--vary {text}: spacing must be log or lin, got {kind!r}")
    if n == 1:
        values = np.array([start])
    split_key(key.strip())
    return Vary(key.strip(), tuple(float(v) for v in values))


def grid(varies: Sequence[Vary]) -> list[Variation]:
    """The full grid: every combination, the last ``--vary`` varying fastest."""
    keys = [v.key for v in varies]
    if len(set(keys)) != len(keys):
        raise ScenarioError(f"--vary: a key is given twice ({', '.join(keys)})")
    return [dict(zip(keys, combo)) for combo in itertools.product(*(v.values for v in varies))]


# --- sweep results -----------------------------------------------------------------------
SWEEP_COLUMNS_DOC = """\
one row per variation:
  <KEY> ...                 the varied values, one column per --vary
  status                    finished | diverged (the whole batch stops at the first non-finite value)
  t_conv_phase_<k>          convergence time of θ̂ in constant-θ phase k (1, 2, ...): the earliest
                            time after which every sample of the phase has each component within
                            the tolerance of θ (as `rollobs run`); nan if not converged by its end
  rms_state_err             RMS over the run of |X − X̂| (v_y [m/s], r [rad/s]) on the output grid
  rms_norm_err              RMS over the run of norm_err = ‖(X̃, z̃)‖
  theta_hat_err_final_<i>   θ̂_i − θ_i at the end
  theta_hat_relerr_final    ‖θ̂ − θ‖ / ‖θ‖ at the end"""

SWEEP_FIELDS = ("X", "X_hat", "theta", "theta_hat", "norm_err")


def sweep_rows(variations: Sequence[Variation], trajs: Sequence[Trajectory], tol: float = CONVERGENCE_TOL) -> list[dict]:
    rows = []
    for var, tr in zip(variations, trajs):
        row: dict[str, Any] = dict(var)
        row["status"] = tr.status
        for k, ph in enumerate(convergence_times(tr, tol), start=1):
            row[f"t_conv_phase_{k}"] = math.nan if ph["t_converged"] is None else ph["t_converged"]
        X_err = tr.X - tr.X_hat
        row["rms_state_err"] = float(np.sqrt(np.mean(np.sum(X_err**2, axis=-1))))
        row["rms_norm_err"] = float(np.sqrt(np.mean(tr.norm_err**2)))
        d = tr.theta_hat[-1] - tr.theta[-1]
        for i, di in enumerate(d, start=1):
            row[f"theta_hat_err_final_{i}"] = float(di)
        row["theta_hat_relerr_final"] = float(np.linalg.norm(d) / np.linalg.norm(tr.theta[-1]))
        rows.append(row)
    return pad_phases(rows)


def pad_phases(rows: list[dict]) -> list[dict]:
    """The same columns in every row: a schedule with fewer phases gets nan."""
    n_phases = max(sum(1 for c in r if c.startswith("t_conv_phase_")) for r in rows)
    for row in rows:
        for k in range(1, n_phases + 1):
            row.setdefault(f"t_conv_phase_{k}", math.nan)
    return rows


def sweep_columns(rows: Sequence[dict], keys: Sequence[str]) -> list[str]:
    n_phases = max(sum(1 for c in r if c.startswith("t_conv_phase_")) for r in rows)
    n_theta = sum(1 for c in rows[0] if c.startswith("theta_hat_err_final_"))
    return [*keys, "status", *[f"t_conv_phase_{k}" for k in range(1, n_phases + 1)], "rms_state_err",
            "rms_norm_err", *[f"theta_hat_err_final_{i}" for i in range(1, n_theta + 1)], "theta_hat_relerr_final"]


def write_sweep_csv(path: Path, rows: Sequence[dict], keys: Sequence[str]) -> None:
    cols = sweep_columns(rows, keys)
    write_rows(path, cols, ([r[c] for c in cols] for r in rows))


def sweep(base: Scenario, varies: Sequence[Vary], *, tol: float = CONVERGENCE_TOL, batch_size: int = 256,
          progress: Callable[[float], None] | None = None) -> tuple[list[Variation], list[dict]]:
    """Run the full grid of ``varies`` in batches of at most ``batch_size``."""
    variations = grid(varies)
    members = [apply_variation(base, v) for v in variations]  # every member checked before anything runs
    rows: list[dict] = []
    for i in range(0, len(variations), batch_size):
        chunk = members[i:i + batch_size]

        def prog(frac: float, done=i, n=len(chunk)) -> None:
            if progress is not None:
                progress((done + frac * n) / len(variations))

        trajs = simulate_batch(base, chunk, fields=SWEEP_FIELDS, progress=prog)
        rows += sweep_rows(variations[i:i + batch_size], trajs, tol)
    return variations, pad_phases(rows)
