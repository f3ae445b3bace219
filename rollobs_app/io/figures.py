"""The paper's result figures (Romano et al., Section 4.2) from any Trajectory.

* ``theta_hat``: θ̂_i converging to θ_i per axle, through the jump of θ;
* ``norms``: ‖(X, z)‖, ‖(X̂, ẑ)‖ and ‖(X̃, z̃)‖ for t ≤ 2 s;
* ``profiles``: the bristle profiles z_i(ξ), ẑ_i(ξ) of both axles at chosen times.

A run without truth (on a measured log: ``estimate``, a recording of ``estimate --rrd``
or of the dashboard on a log) has no θ, X or z: ``theta_hat`` and ``profiles`` draw the
estimate alone, ``norms`` is left out, and the figures of the estimate come instead:

* ``states``: v̂_y and r̂;
* ``measurements``: Y1, Y2 against Ŷ1, Ŷ2 (their range without the first transient), and
  the innovation Y − Ŷ of each axle on its own scale;
* ``pe``: the PE level on a log axis, with the scenario's threshold.

``plan`` says which a run gets. Each is written as PNG and SVG. matplotlib is an optional extra (``rollobs[plot]``),
imported only when a figure is drawn; without it ``FiguresError`` says how to get it.
A Trajectory from a live run (1000 Hz) or from a recording (100 Hz) both work.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import FiguresError
from ..models import DEFAULT, MODELS

PLOT_HINT = "figures need matplotlib: pip install 'rollobs[plot]'"
NORMS_UNTIL = 2.0  # [s], the paper's window for the norms
TRANSIENT = 0.1  # [s] left out of the measurements' y range (Y2 starts near −10 000 m/s²)
PAPER = ("theta_hat", "norms", "profiles")
NEEDS_TRUTH = ("norms",)


def has_truth(traj) -> bool:
    """Whether the run has a plant's truth (θ, X, z): a run on a measured log has none."""
    return "theta" in traj.data


def plan(traj) -> tuple[list[str], list[str]]:
    """(the figures ``draw`` writes of this run, the paper's figures it leaves out because
    the run has no truth). ``profiles`` is drawn only at times inside the run."""
    if has_truth(traj):
        return list(PAPER), []
    drawn = [n for n in PAPER if n not in NEEDS_TRUTH] + ["states"]
    drawn += ["measurements"] if "Y1_hat" in traj.data else []
    return drawn + ["pe"], list(NEEDS_TRUTH)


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


def _model(traj):
    sc = getattr(traj, "scenario", None)
    return sc.model.model if sc is not None else MODELS[DEFAULT]


def _patches(traj) -> list[str]:
    return [p.name for p in _model(traj).patches]


def _labels(traj, key: str) -> list[tuple[str, str]]:
    """(name, unit) of each column of the array ``key``, as the model names it."""
    return [(c.label.removesuffix(" true"), c.unit) for c in _model(traj).columns if c.key == key]


def theta_figure(traj):
    """θ̂ against θ per axle over the whole run, the jump times marked (θ̂ alone without truth)."""
    fig = _figure(figsize=(7.0, 4.6))
    names = _patches(traj)
    axes = np.atleast_1d(fig.subplots(len(names), 1, sharex=True, squeeze=False)[:, 0])
    truth = has_truth(traj)
    theta_hat = np.asarray(traj.theta_hat)
    theta = np.asarray(traj.theta) if truth else None
    jumps = traj.t[1:][np.any(theta[1:] != theta[:-1], axis=1)] if truth else []
    for i, (ax, name) in enumerate(zip(axes, names)):
        if truth:
            ax.plot(
                traj.t,
                theta[:, i],
                color="0.2",
                lw=1.2,
                ls="--",
                drawstyle="steps-post",
                label=rf"$\theta_{i + 1}$ (true)",
            )
        ax.plot(traj.t, theta_hat[:, i], color="C1", lw=1.5, label=rf"$\hat\theta_{i + 1}$")
        for tj in jumps:
            ax.axvline(tj, color="0.6", lw=0.8, ls=":")
        top = max(float(np.max(theta[:, i])) if truth else 0.0, float(np.percentile(theta_hat[:, i], 99)))
        ax.set_ylim(bottom=min(0.0, float(np.min(theta_hat[:, i]))), top=1.25 * top if top > 0 else None)
        ax.set_ylabel(rf"$\theta_{i + 1}$ ({name})")
        ax.legend(loc="upper right", frameon=False, ncols=2)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(
        rf"{_title(traj)}: $\hat\theta$ converging to $\theta$"
        if truth
        else rf"{_title(traj)}: $\hat\theta$ on a measured log (no true $\theta$)"
    )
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
    """z_i(ξ) and ẑ_i(ξ) of both axles at the samples nearest to ``times`` (ẑ alone without truth)."""
    times = list(times)
    truth = "z" in traj.data
    names = _patches(traj)
    fig = _figure(figsize=(2.6 * max(len(times), 1) + 1.0, 2.4 * len(names)))
    axes = np.atleast_2d(fig.subplots(len(names), len(times), sharex=True, squeeze=False))
    xi = np.asarray(traj.xi)
    for j, t in enumerate(times):
        k = int(np.argmin(np.abs(traj.t - t)))
        for i, name in enumerate(names):
            ax = axes[i, j]
            if truth:
                ax.plot(xi, 1000 * traj.z[k, i], color="C0", lw=1.5, label=r"$z_i$ (true)")
            ax.plot(xi, 1000 * traj.z_hat[k, i], color="C1", lw=1.5, ls="--", label=r"$\hat z_i$ (estimate)")
            ax.grid(alpha=0.3)
            if i == 0:
                ax.set_title(f"t = {traj.t[k]:.3g} s")
            if j == 0:
                ax.set_ylabel(f"{name}: deflection [mm]")
            if i == len(names) - 1:
                ax.set_xlabel(r"$\xi$ [-]")
            if i == 0 and j == len(times) - 1:
                ax.legend(frameon=False, fontsize="small")
    fig.suptitle(
        f"{_title(traj)}: bristle profiles, truth and estimate"
        if truth
        else f"{_title(traj)}: bristle profiles ẑ (no true z on a log)"
    )
    return fig


def states_figure(traj):
    """The estimated states over the run (against the true ones where the run has them)."""
    states = _labels(traj, "X")
    fig = _figure(figsize=(7.0, 2.3 * len(states)))
    axes = np.atleast_1d(fig.subplots(len(states), 1, sharex=True, squeeze=False)[:, 0])
    for j, (ax, (name, unit)) in enumerate(zip(axes, states)):
        label = f"{name} [{unit}]" if unit else name
        if "X" in traj.data:
            ax.plot(traj.t, traj.X[:, j], color="0.2", lw=1.2, ls="--", label="true")
        ax.plot(traj.t, traj.X_hat[:, j], color="C1", lw=1.5, label="estimate")
        ax.set_ylabel(label)
        ax.legend(loc="upper right", frameon=False)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(f"{_title(traj)}: the estimated states {', '.join(n for n, _ in states)}")
    return fig


def _range_after(t, values, after: float) -> tuple[float, float] | None:
    """The y range of ``values`` (time first) from ``after`` on, with a margin; None if empty."""
    keep = t >= after if np.any(t >= after) else np.ones(len(t), bool)
    v = np.asarray(values)[keep]
    v = v[np.isfinite(v)]
    if v.size == 0:
        return None
    lo, hi = float(v.min()), float(v.max())
    pad = 0.05 * (hi - lo) or 0.05 * max(abs(lo), 1e-12)
    return lo - pad, hi + pad


def measurements_figure(traj):
    """Y against Ŷ (left) and the innovation Y − Ŷ (right), per measurement, both axles;
    y ranges from ``TRANSIENT`` s on, so the start's transient does not flatten the rest."""
    fig = _figure(figsize=(10.0, 5.2))
    axes = fig.subplots(2, 2, sharex=True)
    t = traj.t
    after = float(t[0]) + TRANSIENT if t[-1] - t[0] > 2 * TRANSIENT else float(t[0])
    for r, key in enumerate(("Y1", "Y2")):
        unit = _labels(traj, key)[0][1]
        y, y_hat = np.asarray(traj.data[key]), np.asarray(traj.data[f"{key}_hat"])
        ax, ax_i = axes[r]
        for i, (name, colour) in enumerate(zip(_patches(traj), ("C0", "C3"))):
            ax.plot(t, y[:, i], color=colour, lw=1.0, label=f"{key} {name}")
            ax.plot(t, y_hat[:, i], color=colour, lw=1.5, ls="--", alpha=0.8, label=f"Ŷ{key[1:]} {name}")
            ax_i.plot(t, y[:, i] - y_hat[:, i], color=colour, lw=1.0, label=f"{name}")
        for a, values in ((ax, np.c_[y, y_hat]), (ax_i, y - y_hat)):
            lim = _range_after(t, values, after)
            if lim is not None:
                a.set_ylim(*lim)
            a.grid(alpha=0.3)
        ax.set_ylabel(f"{key} [{unit}]")
        ax_i.set_ylabel(f"{key} − Ŷ{key[1:]} [{unit}]")
        ax.legend(loc="best", frameon=False, ncols=2, fontsize="small")
        ax_i.legend(loc="best", frameon=False, ncols=2, fontsize="small")
    axes[0, 0].set_title("measured (solid) and predicted (dashed)")
    axes[0, 1].set_title("innovation Y − Ŷ")
    for a in axes[-1]:
        a.set_xlabel("t [s]")
    fig.suptitle(f"{_title(traj)}: measurements against the observer's prediction (y ranges from t = {after:g} s)")
    return fig


def pe_figure(traj):
    """The PE level over the run on a log axis, with the scenario's threshold."""
    fig = _figure(figsize=(7.0, 3.4))
    ax = fig.subplots()
    pe = np.asarray(traj.pe_level, float)
    ax.plot(traj.t, np.where(pe > 0, pe, np.nan), color="C2", lw=1.5, label="PE level")
    sc = getattr(traj, "scenario", None)
    if sc is not None:
        ax.axhline(
            sc.run.pe_threshold, color="0.5", lw=1.0, ls=":", label=f"identifiable above {sc.run.pe_threshold:g}"
        )
    if np.any(pe > 0):
        ax.set_yscale("log")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("PE level")
    ax.grid(alpha=0.3, which="both")
    ax.legend(loc="lower right", frameon=False)
    fig.suptitle(f"{_title(traj)}: persistence of excitation")
    return fig


def draw(
    traj,
    out: Path,
    *,
    profile_times: list[float] | tuple[float, ...] = (0.01, 1.0, 5.5),
    formats: tuple[str, ...] = ("png", "svg"),
    dpi: int = 150,
) -> list[Path]:
    """Write the figures of ``plan`` (theta_hat, norms and profiles; without truth
    theta_hat, profiles, states, measurements and pe) as each of ``formats`` into
    ``out``; profile times outside the run are left out (see ``split_profile_times``).
    The paths."""
    require_matplotlib()
    check_formats(formats)
    if len(traj.t) < 2:
        raise FiguresError("the run has fewer than two samples: nothing to draw")
    inside, _ = split_profile_times(traj, profile_times)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise FiguresError(f"{out}: cannot create the directory: {e.strerror}") from None
    makers = {
        "theta_hat": theta_figure,
        "norms": norms_figure,
        "states": states_figure,
        "measurements": measurements_figure,
        "pe": pe_figure,
        "profiles": lambda tr: profiles_figure(tr, inside) if inside else None,
    }
    figs = {name: makers[name](traj) for name in plan(traj)[0]}
    figs = {name: fig for name, fig in figs.items() if fig is not None}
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
