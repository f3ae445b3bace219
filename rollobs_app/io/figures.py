"""The paper's result figures (Romano et al., Section 4.2) from any Trajectory.

* ``theta_hat``: θ̂_i converging to θ_i per axle, through the jump of θ;
* ``norms``: ‖(X, z)‖, ‖(X̂, ẑ)‖ and ‖(X̃, z̃)‖ for t ≤ 2 s;
* ``profiles``: the bristle profiles z_i(ξ), ẑ_i(ξ) of both axles at chosen times.

Each is written as PNG and SVG. matplotlib is an optional extra (``rollobs[plot]``),
imported only when a figure is drawn; without it ``FiguresError`` says how to get it.
A Trajectory from a live run (1000 Hz) or from a recording (100 Hz) both work.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import FiguresError

PLOT_HINT = "figures need matplotlib: pip install 'rollobs[plot]'"
NORMS_UNTIL = 2.0  # [s], the paper's window for the norms


def require_matplotlib() -> None:
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        raise FiguresError(PLOT_HINT) from None


def check_formats(formats) -> None:
    bad = [f for f in formats if f not in ("png", "svg", "pdf")]
    if bad or not formats:
        raise FiguresError(f"--formats: unknown format {bad[0] if bad else ''!r} (use png, svg or pdf)")


def _figure(**kw):
    require_matplotlib()
    from matplotlib.figure import Figure  # object-oriented: no pyplot, no GUI backend

    return Figure(layout="constrained", **kw)


def split_profile_times(traj, times) -> tuple[list[float], list[float]]:
    """(times inside the run, times outside it)."""
    t0, t1 = float(traj.t[0]), float(traj.t[-1])
    inside = [t for t in times if t0 - 1e-12 <= t <= t1 + 1e-12]
    return inside, [t for t in times if t not in inside]


def _title(traj) -> str:
    sc = getattr(traj, "scenario", None)
    return sc.meta.name if sc is not None else "run"


def theta_figure(traj):
    """θ̂ against θ per axle over the whole run, the jump times marked."""
    fig = _figure(figsize=(7.0, 4.6))
    axes = fig.subplots(2, 1, sharex=True)
    theta, theta_hat = np.asarray(traj.theta), np.asarray(traj.theta_hat)
    jumps = traj.t[1:][np.any(theta[1:] != theta[:-1], axis=1)]
    for i, (ax, name) in enumerate(zip(axes, ("front", "rear"))):
        ax.plot(traj.t, theta[:, i], color="0.2", lw=1.2, ls="--", drawstyle="steps-post",
                label=rf"$\theta_{i + 1}$ (true)")
        ax.plot(traj.t, theta_hat[:, i], color="C1", lw=1.5, label=rf"$\hat\theta_{i + 1}$")
        for tj in jumps:
            ax.axvline(tj, color="0.6", lw=0.8, ls=":")
        top = max(float(np.max(theta[:, i])), float(np.percentile(theta_hat[:, i], 99)))
        ax.set_ylim(bottom=min(0.0, float(np.min(theta_hat[:, i]))), top=1.25 * top)
        ax.set_ylabel(rf"$\theta_{i + 1}$ ({name} axle)")
        ax.legend(loc="upper right", frameon=False, ncols=2)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(rf"{_title(traj)}: $\hat\theta$ converging to $\theta$")
    return fig


def norms_figure(traj, until: float = NORMS_UNTIL):
    """‖(X, z)‖, ‖(X̂, ẑ)‖, ‖(X̃, z̃)‖ for t ≤ ``until``."""
    fig = _figure(figsize=(7.0, 3.8))
    ax = fig.subplots()
    keep = traj.t <= until + 1e-12
    t = traj.t[keep]
    ax.plot(t, traj.norm_true[keep], color="C0", lw=1.5, label=r"$\|(X, z)\|$")
    ax.plot(t, traj.norm_hat[keep], color="C1", lw=1.5, ls="--", label=r"$\|(\hat X, \hat z)\|$")
    ax.plot(t, traj.norm_err[keep], color="C3", lw=1.5, label=r"$\|(\tilde X, \tilde z)\|$")
    ax.set_xlim(t[0], t[-1])
    ax.set_xlabel("t [s]")
    ax.set_ylabel("norm")
    ax.grid(alpha=0.3)
    ax.legend(frameon=False)
    fig.suptitle(f"{_title(traj)}: state, estimate and error norms, t ≤ {until:g} s")
    return fig


def profiles_figure(traj, times):
    """z_i(ξ) and ẑ_i(ξ) of both axles at the samples nearest to ``times``."""
    times = list(times)
    fig = _figure(figsize=(2.6 * max(len(times), 1) + 1.0, 4.8))
    axes = np.atleast_2d(fig.subplots(2, len(times), sharex=True, squeeze=False))
    xi = np.asarray(traj.xi)
    for j, t in enumerate(times):
        k = int(np.argmin(np.abs(traj.t - t)))
        for i, name in enumerate(("front", "rear")):
            ax = axes[i, j]
            ax.plot(xi, 1000 * traj.z[k, i], color="C0", lw=1.5, label=r"$z_i$ (true)")
            ax.plot(xi, 1000 * traj.z_hat[k, i], color="C1", lw=1.5, ls="--", label=r"$\hat z_i$ (estimate)")
            ax.grid(alpha=0.3)
            if i == 0:
                ax.set_title(f"t = {traj.t[k]:.3g} s")
            if j == 0:
                ax.set_ylabel(f"{name}: deflection [mm]")
            if i == 1:
                ax.set_xlabel(r"$\xi$ [-]")
            if i == 0 and j == len(times) - 1:
                ax.legend(frameon=False, fontsize="small")
    fig.suptitle(f"{_title(traj)}: bristle profiles, truth and estimate")
    return fig


def draw(traj, out: Path, *, profile_times: list[float] | tuple[float, ...] = (0.01, 1.0, 5.5),
         formats: tuple[str, ...] = ("png", "svg"), dpi: int = 150) -> list[Path]:
    """Write theta_hat, norms and profiles as each of ``formats`` into ``out``;
    profile times outside the run are left out (see ``split_profile_times``). The paths."""
    require_matplotlib()
    check_formats(formats)
    if len(traj.t) < 2:
        raise FiguresError("the run has fewer than two samples: nothing to draw")
    inside, _ = split_profile_times(traj, profile_times)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise FiguresError(f"{out}: cannot create the directory: {e.strerror}") from None
    figs = {"theta_hat": theta_figure(traj), "norms": norms_figure(traj)}
    if inside:
        figs["profiles"] = profiles_figure(traj, inside)
    paths = []
    for name, fig in figs.items():
        for fmt in formats:
            path = out / f"{name}.{fmt}"
            try:
                fig.savefig(path, dpi=dpi)
            except OSError as e:
                raise FiguresError(f"{path}: cannot write: {e.strerror}") from None
            paths.append(path)
    return paths
