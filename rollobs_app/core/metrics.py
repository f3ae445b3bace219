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
    component of θ̂ within ``tol`` (relative) of θ (``t_converged``; None if the phase
    ends unconverged), and the same counted from the phase's start, the change of θ
    that begins it (``after``): how every readout and table reports it."""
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
        t0 = float(traj.t[i0])
        after = None if t_conv is None else t_conv - t0
        out.append(dict(t_start=t0, theta=theta[0].tolist(), t_converged=t_conv, after=after))
    return out


def phase_bias(traj: Trajectory, window: float = 1.0) -> list[np.ndarray]:
    """Per constant-θ phase: θ̂'s bias, the mean of (θ̂_i − θ_i)/θ_i over the phase's
    last ``window`` seconds (all of it if shorter), one value per component."""
    out = []
    for i0, i1 in phases(traj):
        t = traj.t[i0:i1]
        last = t >= t[-1] - window - 1e-9
        theta, theta_hat = traj.theta[i0:i1][last], traj.theta_hat[i0:i1][last]
        out.append(np.mean((theta_hat - theta) / theta, axis=0))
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
        status=traj.status,
        message=traj.message,
        t_end=float(traj.t[-1]),
        theta_hat_final=traj.theta_hat[-1].tolist(),
        theta_final=traj.theta[-1].tolist(),
        tolerance=tol,
        phases=convergence_times(traj, tol),
        norm_err_settle_1pct=settle_time(traj, 0.01),
    )


def format_summary(s: dict) -> str:
    def vec(v):
        return "[" + ", ".join(f"{x:.4f}" for x in v) + "]"

    lines = [
        f"status: {s['status']}" + (f" ({s['message']})" if s["message"] else "") + f", t = {s['t_end']:.4g} s",
        f"final θ̂ = {vec(s['theta_hat_final'])}   (θ = {vec(s['theta_final'])})",
    ]
    for k, ph in enumerate(s["phases"]):  # (a recording's stored summary may predate ``after``)
        tc, start = ph["t_converged"], "the change" if k else "the start"
        when = (
            f"converged {tc - ph['t_start']:.3f} s after {start} (t = {tc:.3f} s"
            if tc is not None
            else "not converged ("
        )
        lines.append(
            f"phase from t = {ph['t_start']:.3f} s, θ = {vec(ph['theta'])}: {when}, within {100 * s['tolerance']:g} %)"
        )
    st = s["norm_err_settle_1pct"]
    lines.append(
        "‖(X̃, z̃)‖ below 1 % of its initial value "
        + (f"from t = {st:.3f} s on" if st is not None else "not for good by the end")
    )
    return "\n".join(lines)


# below this median pe_level (docs/model.md, section 3) θ is not identifiable from the
# run: the paper's run has ~0.07, the same car without steering ~2e-6 (the default of
# the scenario key run.pe_threshold)
PE_IDENTIFIABLE = 1e-3


def estimate_summary(
    traj: Trajectory, window: float = 1.0, tol: float = CONVERGENCE_TOL, threshold: float = PE_IDENTIFIABLE
) -> dict:
    """What a run without truth (a measured log) tells of θ: the final θ̂; the time from
    which θ̂ stays within ``tol`` (relative) of it, if that leaves ``window`` seconds
    before the end (else None: not settled); θ̂'s spread (max − min) over the last
    ``window``; the median pe_level after the first window; and a status: "ok",
    "not settled", "not identifiable" (PE below ``threshold``) or "diverged"."""
    t, th = traj.t, traj.theta_hat
    final = th[-1]
    off = np.flatnonzero(np.any(np.abs(th - final) > tol * np.abs(final), axis=1))
    settled = float(t[0]) if len(off) == 0 else float(t[min(off[-1] + 1, len(t) - 1)])
    if settled > t[-1] - window:
        settled = None
    last = t >= t[-1] - window
    spread = (th[last].max(axis=0) - th[last].min(axis=0)).tolist()
    after = t >= min(t[0] + window, t[-1])
    pe = float(np.median(traj.pe_level[after]))
    if traj.status != "finished":
        status = "diverged"
    elif pe < threshold:
        status = "not identifiable"
    else:
        status = "ok" if settled is not None else "not settled"
    return dict(
        status=status,
        message=traj.message,
        t_end=float(t[-1]),
        theta_hat_final=final.tolist(),
        settled_at=settled,
        spread=spread,
        window=window,
        tolerance=tol,
        pe_level=pe,
        pe_threshold=threshold,
    )


def format_estimate_summary(s: dict) -> str:
    vec = "[" + ", ".join(f"{x:.4f}" for x in s["theta_hat_final"]) + "]"
    lines = [
        f"status: {s['status']}" + (f" ({s['message']})" if s["message"] else "") + f", t = {s['t_end']:.4g} s",
        f"final θ̂ = {vec}, spread over the last {s['window']:g} s: " + ", ".join(f"{x:.2g}" for x in s["spread"]),
    ]
    st = s["settled_at"]
    lines.append(
        f"θ̂ within {100 * s['tolerance']:g} % of its final value "
        + (f"from t = {st:.3f} s on" if st is not None else f"not for the last {s['window']:g} s")
    )
    lines.append(
        f"PE level (median after the first {s['window']:g} s): {s['pe_level']:.3g}"
        + (
            ""
            if s["pe_level"] >= s["pe_threshold"]
            else f", below {s['pe_threshold']:g}: the input does not excite the tyres enough for θ to be "
            "identifiable from this log"
        )
    )
    return "\n".join(lines)
