"""Figures of merit of a run: θ̂ convergence per constant-θ phase, observer settling."""

from __future__ import annotations

import numpy as np

from .outputs import Trajectory

# θ̂ counts as converged while every component is within this fraction of θ
CONVERGENCE_TOL = 0.02


def phases(traj: Trajectory) -> list[tuple[int, int]]:
    """Index ranges [i0, i1) over which the true θ stays constant."""
    theta = traj.theta
    change = np.flatnonzero(np.any(theta[1:] != theta[:-1], axis=1)) + 1
    edges = [0, *change.tolist(), len(traj.t)]
    return [(a, b) for a, b in zip(edges, edges[1:]) if b > a]


def convergence_times(traj: Trajectory, tol: float = CONVERGENCE_TOL) -> list[dict]:
    """Per phase: the earliest time after which every sample of the phase has each
    component of θ̂ within ``tol`` (relative) of θ; None if the phase ends unconverged."""
    out = []
    for i0, i1 in phases(traj):
        theta, theta_hat = traj.theta[i0:i1], traj.theta_hat[i0:i1]
        bad = np.any(np.abs(theta_hat - theta) > tol * np.abs(theta), axis=1)
        idx = np.flatnonzero(bad)
        if len(idx) == 0:
            t_conv = float(traj.t[i0])
        elif idx[-1] == i1 - i0 - 1:
            t_conv = None
        else:
            t_conv = float(traj.t[i0 + idx[-1] + 1])
        out.append(dict(t_start=float(traj.t[i0]), theta=theta[0].tolist(), t_converged=t_conv))
    return out


def settle_time(traj: Trajectory, fraction: float = 0.01) -> float | None:
    """The time after which norm_err stays below ``fraction`` of its initial value."""
    e = traj.norm_err
    above = np.flatnonzero(e >= fraction * e[0])
    if len(above) == 0:
        return float(traj.t[0])
    if above[-1] == len(e) - 1:
        return None
    return float(traj.t[above[-1] + 1])


def summary(traj: Trajectory, tol: float = CONVERGENCE_TOL) -> dict:
    return dict(
        status=traj.status, message=traj.message, t_end=float(traj.t[-1]),
        theta_hat_final=traj.theta_hat[-1].tolist(), theta_final=traj.theta[-1].tolist(),
        tolerance=tol, phases=convergence_times(traj, tol), norm_err_settle_1pct=settle_time(traj, 0.01),
    )


def format_summary(s: dict) -> str:
    def vec(v):
        return "[" + ", ".join(f"{x:.4f}" for x in v) + "]"

    lines = [f"status: {s['status']}" + (f" ({s['message']})" if s["message"] else "") + f", t = {s['t_end']:.4g} s",
             f"final θ̂ = {vec(s['theta_hat_final'])}   (θ = {vec(s['theta_final'])})"]
    for ph in s["phases"]:
        tc = ph["t_converged"]
        when = f"converged at t = {tc:.3f} s" if tc is not None else "not converged"
        lines.append(f"phase from t = {ph['t_start']:.3f} s, θ = {vec(ph['theta'])}: {when} "
                     f"(within {100 * s['tolerance']:g} %)")
    st = s["norm_err_settle_1pct"]
    lines.append("‖(X̃, z̃)‖ below 1 % of its initial value " +
                 (f"from t = {st:.3f} s on" if st is not None else "not for good by the end"))
    return "\n".join(lines)
