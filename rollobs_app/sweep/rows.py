"""The rows of a sweep: figures of merit per variation, the sweep CSV, and statistics
over one varied key (``aggregate``, e.g. Monte-Carlo over noise seeds)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..core.metrics import CONVERGENCE_TOL, convergence_times, phase_bias
from ..core.outputs import Trajectory
from ..io.export import rows_bytes, write_rows
from ..scenario import Variation

SWEEP_COLUMNS_DOC = """\
one row per variation:
  <KEY> ...                 the varied values, one column per --vary
  status                    finished | diverged (the whole batch stops at the first non-finite value)
  t_conv_since_change_<k>   θ̂'s convergence time in constant-θ phase k (1, 2, ...), counted from
                            the change of θ that starts the phase (phase 1: from t = 0): how long
                            until every later sample of the phase has each component within the
                            tolerance of θ (as `rollobs run` and the dashboard count it); nan if
                            not converged by the phase's end
  rms_state_err             RMS over the run of |X − X̂| (in the states' units) on the output grid
  rms_norm_err              RMS over the run of norm_err = ‖(X̃, z̃)‖
  theta_hat_err_final_<i>   θ̂_i − θ_i at the end
  theta_hat_relerr_final    ‖θ̂ − θ‖ / ‖θ‖ at the end
  rms_theta_hat_err_last_1s RMS of ‖θ̂ − θ‖ over the last second of the run (all of it if shorter)
  theta_hat_bias_<k>_<i>    θ̂_i's bias in constant-θ phase k: the mean of (θ̂_i − θ_i)/θ_i over the
                            phase's last second (docs/model-error.md)

with --aggregate KEY, one row per combination of the other keys, over the values of KEY:
  <KEY> ...                 the other varied values
  n_runs                    runs in the group
  n_diverged                runs whose status is not finished
  n_not_converged           finished runs with a phase in which θ̂ did not converge
  <metric>_mean, _std, _q05, _q95
                            mean, sample standard deviation (ddof 1), 5 % and 95 % quantiles
                            (linear interpolation) of each metric above over the group's runs
                            where it is finite (nan where none is)"""

SWEEP_FIELDS = ("X", "X_hat", "theta", "theta_hat", "norm_err")
LAST_SECONDS = 1.0  # [s] the window of rms_theta_hat_err_last_1s


def sweep_rows(
    variations: Sequence[Variation], trajs: Sequence[Trajectory], tol: float = CONVERGENCE_TOL
) -> list[dict]:
    rows = []
    for var, tr in zip(variations, trajs):
        row: dict[str, Any] = dict(var)
        row["status"] = tr.status
        for k, ph in enumerate(convergence_times(tr, tol), start=1):
            row[f"t_conv_since_change_{k}"] = math.nan if ph["after"] is None else ph["after"]
        X_err = tr.X - tr.X_hat
        row["rms_state_err"] = float(np.sqrt(np.mean(np.sum(X_err**2, axis=-1))))
        row["rms_norm_err"] = float(np.sqrt(np.mean(tr.norm_err**2)))
        d = tr.theta_hat[-1] - tr.theta[-1]
        for i, di in enumerate(d, start=1):
            row[f"theta_hat_err_final_{i}"] = float(di)
        row["theta_hat_relerr_final"] = float(np.linalg.norm(d) / np.linalg.norm(tr.theta[-1]))
        last = tr.t >= tr.t[-1] - LAST_SECONDS - 1e-9
        err = np.linalg.norm(tr.theta_hat[last] - tr.theta[last], axis=-1)
        row["rms_theta_hat_err_last_1s"] = float(np.sqrt(np.mean(err**2)))
        for k, bias in enumerate(phase_bias(tr, LAST_SECONDS), start=1):
            row.update({f"theta_hat_bias_{k}_{i}": float(b) for i, b in enumerate(bias, start=1)})
        rows.append(row)
    return pad_phases(rows)


def pad_phases(rows: list[dict]) -> list[dict]:
    """The same columns in every row: a schedule with fewer phases gets nan."""
    n_phases = max(sum(1 for c in r if c.startswith("t_conv_since_change_")) for r in rows)
    for row in rows:
        for c in _phase_columns(n_phases, _components(row)):
            row.setdefault(c, math.nan)
    return rows


def _components(row: dict) -> int:
    return sum(1 for c in row if c.startswith("theta_hat_err_final_"))


def _phase_columns(n_phases: int, n_theta: int) -> list[str]:
    return [f"t_conv_since_change_{k}" for k in range(1, n_phases + 1)] + [
        f"theta_hat_bias_{k}_{i}" for k in range(1, n_phases + 1) for i in range(1, n_theta + 1)
    ]


def sweep_columns(rows: Sequence[dict], keys: Sequence[str]) -> list[str]:
    n_phases = max(sum(1 for c in r if c.startswith("t_conv_since_change_")) for r in rows)
    n_theta = _components(rows[0])
    bias = _phase_columns(n_phases, n_theta)[n_phases:]
    return [
        *keys,
        "status",
        *[f"t_conv_since_change_{k}" for k in range(1, n_phases + 1)],
        "rms_state_err",
        "rms_norm_err",
        *[f"theta_hat_err_final_{i}" for i in range(1, n_theta + 1)],
        "theta_hat_relerr_final",
        "rms_theta_hat_err_last_1s",
        *bias,
    ]


def write_sweep_csv(path: Path, rows: Sequence[dict], keys: Sequence[str]) -> None:
    Path(path).write_bytes(sweep_csv_bytes(rows, keys))


def sweep_csv_bytes(rows: Sequence[dict], keys: Sequence[str]) -> bytes:
    """``write_sweep_csv``'s file as bytes (the dashboard's map export)."""
    cols = sweep_columns(rows, keys)
    return rows_bytes(cols, ([r[c] for c in cols] for r in rows))


STATISTICS = ("mean", "std", "q05", "q95")


def _stats(values: np.ndarray) -> dict[str, float]:
    v = values[np.isfinite(values)]
    if len(v) == 0:
        return dict.fromkeys(STATISTICS, math.nan)
    return dict(
        mean=float(np.mean(v)),
        std=float(np.std(v, ddof=1)) if len(v) > 1 else math.nan,
        q05=float(np.quantile(v, 0.05)),
        q95=float(np.quantile(v, 0.95)),
    )


def aggregate(rows: Sequence[dict], keys: Sequence[str], over: str) -> tuple[list[dict], list[str]]:
    """One row per combination of ``keys`` other than ``over`` (in grid order): the
    statistics of every metric over the rows that differ only in ``over``; and the
    columns. The metrics are the sweep columns after ``status``."""
    others = [k for k in keys if k != over]
    metrics = sweep_columns(rows, keys)[len(keys) + 1 :]
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault(tuple(r[k] for k in others), []).append(r)
    out = []
    for combo, group in groups.items():
        finished = [r for r in group if r["status"] == "finished"]
        row: dict[str, Any] = dict(zip(others, combo))
        row.update(
            n_runs=len(group),
            n_diverged=len(group) - len(finished),
            n_not_converged=sum(
                any(math.isnan(r[c]) for c in r if c.startswith("t_conv_since_change_")) for r in finished
            ),
        )
        for m in metrics:
            for stat, value in _stats(np.array([r[m] for r in group], dtype=float)).items():
                row[f"{m}_{stat}"] = value
        out.append(row)
    columns = [*others, "n_runs", "n_diverged", "n_not_converged", *[f"{m}_{s}" for m in metrics for s in STATISTICS]]
    return out, columns


def write_aggregate_csv(path: Path, rows: Sequence[dict], keys: Sequence[str], over: str) -> None:
    table, cols = aggregate(rows, keys, over)
    write_rows(path, cols, ([r[c] for c in cols] for r in table))
