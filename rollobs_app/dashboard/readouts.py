"""The dashboard's text: the status line, the readout table, the recording and
playback lines. Pure functions of a ``Snapshot`` (markdown strings); nothing here
imports viser, and the UI thread (``Dashboard.show``) pushes what they return."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..models import base as columns
from .live import Snapshot

CONVERGED_WITHIN = "2 %"  # how the readouts name core.metrics.CONVERGENCE_TOL


def fmt(v: float, digits: int = 3) -> str:
    """``digits`` significant digits, exponents short: 50, 0.05, 5e3, 1e12."""
    s = f"{v:.{digits}g}"
    if "e" in s:
        mantissa, exp = s.split("e")
        s = f"{mantissa}e{int(exp)}"
    return s


def exact(v: float) -> str:
    """All the digits a typed value may have (Python reads it back to the same float
    where it has at most 12 significant digits): 50000 → "50000", 1e12 → "1e12"."""
    return fmt(v, 12)


def rel_theta_err(snap: Snapshot) -> np.ndarray:
    """|θ̂ − θ| / |θ| over the snapshot's window."""
    lay = snap.layout
    return rel_err(snap.window[:, lay.idx("theta")], snap.window[:, lay.idx("theta_hat")])


def rel_err(theta: np.ndarray, theta_hat: np.ndarray) -> np.ndarray:
    """|θ̂ − θ| / |θ| row by row of (m, nz) arrays."""
    return np.linalg.norm(theta_hat - theta, axis=1) / np.linalg.norm(theta, axis=1)


def status(snap: Snapshot, controls: bool = True) -> str:
    """The line at the top of the control panel: time, running state, scenario;
    ``controls``: with what the page's own controls can do about a stop (a classroom's
    viewer has none)."""
    if snap.mode == "playback":
        state = "playing" if snap.running else "paused"
        return f"### Playback · t = {snap.t:.2f} s\n{state} at {snap.speed:.2g}× · `{snap.scenario_name}`"
    if snap.status == "diverged":
        advice = " Lower the gain you changed, or press **Reset**." if controls else ""
        return (
            f"### ⚠ Diverged · t = {snap.t:.3f} s\n<span style='color:#d23c3c'>**{snap.message}** — "
            f"paused.{advice}</span>"
        )
    state = f"**{snap.rtf:.2f}× real time** (asked {snap.speed:.3g}×)" if snap.running else "**paused**"
    if snap.mode == "live" and snap.status == "finished":  # stopped where it was to (a lecture step's end)
        state = "**stopped at its end**" + (" (Run goes on, with the last inputs)" if controls else "")
    rec = " · ● rec" if snap.recording else ""
    engine = snap.engine_note or ("compiled engine" if snap.engine == "numba" else "NumPy engine")
    if snap.mode == "log":
        if snap.status == "finished":
            state = "**at the log's end**"
        return (
            f"### Log · t = {snap.t:.2f} of {snap.t_end:.2f} s\n{state} · `{snap.log}` with "
            f"`{snap.scenario_name}`'s {snap.layout.model.section} and gains"
        )
    return f"### t = {snap.t:.2f} s\n{state} · `{snap.scenario_name}` · {engine}{rec}"


def _frozen(snap: Snapshot) -> str | None:
    """The warning once the PE level has stayed below the scenario's limit for a window."""
    pe, window, limit = snap.value("pe_level"), snap.scenario.run.pe_window, snap.scenario.run.pe_threshold
    if snap.t >= window and pe < limit:  # a whole window without excitation
        return (
            f"⚠ **θ̂ frozen: {snap.layout.model.controls.unexcited}** (PE level {pe:.1e} < "
            f"{limit:g} over the last {window:g} s); θ is not identifiable until it does"
        )
    return None


def on_a_log(snap: Snapshot) -> str:
    """The readouts on a measurement log: θ̂ (no truth to compare with), the PE level,
    the innovation, the observer variants', and the 3D view's key."""
    thh = snap.values("theta_hat")
    d = [snap.values(f"Y{k}") - snap.values(f"Y{k}_hat") for k in (1, 2)]
    by = snap.layout.model.by_name
    unit = [by[snap.layout.names(f"Y{k}")[0]].unit for k in (1, 2)]
    rows = [f"| | θ̂ | Y1 − Ŷ1 [{unit[0]}] | Y2 − Ŷ2 [{unit[1]}] |", "|---|---|---|---|"]
    for i, patch in enumerate(snap.layout.model.patches):
        rows.append(f"| {patch.name} | {thh[i]:.3f} | {d[0][i]:+.2e} | {d[1][i]:+.2e} |")
    said = _frozen(snap) or (
        f"A log holds no true θ: θ̂ is judged by its settling, the PE level "
        f"(θ is identifiable above {snap.scenario.run.pe_threshold:g}) and the innovation"
    )
    return (
        "\n".join(rows)
        + f"\n\n{said}  \n{_pe_now(snap)}"
        + variants(snap)
        + (f"\n\n{_scene_key(snap)}" if snap.layout.model.scene is not None else "")
    )


def _pe_now(snap: Snapshot) -> str:
    """The PE level as the readouts give it: now, over the last PE window (``rollobs
    estimate`` gives the median after the first window)."""
    return f"PE level now (over the last {snap.scenario.run.pe_window:g} s) = {snap.value('pe_level'):.3g}"


def _inputs(snap: Snapshot) -> str:
    """What the model's inputs are, in a word or two (its recording's view of them)."""
    return snap.layout.model.views.get("inputs", "input").split(" [")[0]


def _scene_key(snap: Snapshot) -> str:
    """The 3D view's key (no true profile on a log), from the model's scene; "" if it has none."""
    scene = snap.layout.model.scene
    if scene is None:
        return ""
    truth = f"<span style='color:{hex_colour(columns.FRONT)}'>**blue = z (truth)**</span>, " if snap.truth else ""
    return (
        f"{scene.key(snap.value)}; bristles ×{scene.deflection_scale:g}, {truth}"
        f"<span style='color:{hex_colour(columns.HAT)}'>**orange = ẑ (observer)**</span>"
    )


def readouts(snap: Snapshot, key: bool = True) -> str:
    """The Run tab's table of θ, θ̂ and their error, convergence, and the 3D view's key
    (``key``)."""
    if not snap.truth:
        return on_a_log(snap)
    th, thh = snap.values("theta"), snap.values("theta_hat")
    rows = ["| | θ (true) | θ̂ | error |", "|---|---|---|---|"]
    for i, patch in enumerate(snap.layout.model.patches):
        err = 100 * (thh[i] - th[i]) / th[i]
        rows.append(f"| {patch.name} | {th[i]:.3f} | {thh[i]:.3f} | {err:+.1f} % |")
    tol = CONVERGED_WITHIN
    frozen = _frozen(snap)
    if frozen:
        conv = frozen
    elif snap.t_converged is not None:
        if snap.t_change is not None:
            conv = (
                f"θ̂ converged **{snap.t_converged - snap.t_change:.2f} s** after the friction change "
                f"at t = {snap.t_change:.2f} s (within {tol})"
            )
        else:
            conv = f"θ̂ within {tol} of θ since t = {snap.t_converged:.2f} s"
    elif snap.t_change is not None:
        conv = f"θ̂ converging: {snap.t - snap.t_change:.2f} s since the friction change at t = {snap.t_change:.2f} s"
    else:
        conv = f"θ̂ not yet within {tol} of θ"
    ne = snap.value("norm_err")
    ne_text = "≈ 0" if ne < 1e-12 * max(snap.value("norm_true"), 1e-300) else f"{ne:.2e}"
    return (
        "\n".join(rows)
        + f"\n\n{conv}  \n‖(X̃, z̃)‖ = {ne_text}, {_pe_now(snap)}"
        + variants(snap)
        + (f"\n\n{_scene_key(snap)}" if key and snap.layout.model.scene is not None else "")
    )


def variants(snap: Snapshot) -> str:
    """The observer variants beside the main one, now: θ̂, its error, ‖(X̃, z̃)‖ ("" if none);
    on a log, which has no truth, θ̂ and the innovation ‖Y1 − Ŷ1‖."""
    if not snap.variants:
        return ""
    th = snap.values("theta")
    patches = snap.layout.model.patches
    head = "\\|θ̂ − θ\\|/\\|θ\\| | ‖(X̃, z̃)‖" if snap.truth else "‖Y1 − Ŷ1‖"
    names = " | ".join(f"θ̂ {p.name}" for p in patches)
    rows = [f"\n\n| observer | {names} | {head} |", "|---|" + "---|" * len(patches) + "---|" + "---|" * snap.truth]
    last = snap.variant_window[-1]
    main = snap.values("theta_hat")
    off = snap.value("norm_err") if snap.truth else float(np.linalg.norm(snap.values("Y1") - snap.values("Y1_hat")))
    for name, colour, (*thh, ne) in (
        ("main", "inherit", (*main, off)),
        *zip(snap.variants, map(hex_colour, columns.VARIANTS), last.reshape(-1, len(patches) + 1)),
    ):
        err = np.linalg.norm(np.array(thh) - th) / np.linalg.norm(th)
        rows.append(
            f"| <span style='color:{colour}'>**{name}**</span> | "
            + "".join(f"{v:.3f} | " for v in thh)
            + (f"{100 * err:.1f} % | " if snap.truth else "")
            + f"{ne:.2e} |"
        )
    return "\n".join(rows)


def log_line(snap: Snapshot) -> str:
    """On a log, the scenario line: the log (its length, rate and source), not the
    simulated scenario's events, which a log does not have."""
    u = _inputs(snap)
    source = f"a recording's {u}, Y1 and Y2" if str(snap.log).lower().endswith(".rrd") else f"a CSV of {u}, Y1 and Y2"
    return (
        f"<small>Measurement log `{snap.log}`: {snap.t_end:.2f} s, {snap.log_samples} samples at "
        f"{snap.log_rate:.4g} Hz ({source}), with `{snap.scenario_name}`'s {snap.layout.model.section}, gains and "
        f"numerics; its friction, {u} and sensors are the log's.</small>"
    )


def log_edits(snap: Snapshot) -> str:
    """On a log, its timeline of edits: each at its time, those ahead of now marked (a
    seek back re-applies them; *Forget edits after t* drops them)."""
    if not snap.edits:
        return "<small>No edits on this log: the settings of its start.</small>"
    ahead = len(snap.edits) - snap.edits_ahead
    rows = [
        f"t = {ev.t:.2f} s: {ev.key.split('.')[-1]} = {value_text(ev.value)}" + (" (ahead)" if i >= ahead else "")
        for i, ev in enumerate(snap.edits)
    ]
    return (
        "<small>Edits on this log (re-applied at their times after a seek back):  \n" + "  \n".join(rows) + "</small>"
    )


def value_text(v) -> str:
    if isinstance(v, (list, tuple)):
        if v and all(isinstance(x, (int, float)) for x in v):
            return fmt(v[0]) if len(set(v)) == 1 else "[" + ", ".join(fmt(x) for x in v) + "]"
        return f"{len(v)} item{'s' * (len(v) != 1)}"
    return fmt(v) if isinstance(v, (int, float)) else str(v)[:40]


def recording(snap: Snapshot) -> str:
    """The Record tab's line: the file being written, and the last one finished; on a
    log, how its re-estimation is recorded."""
    if snap.mode == "log":
        return (
            "On a log, **Download .rrd** records its re-estimation: the whole log with this run's "
            "settings and edits, as `rollobs estimate LOG --rrd FILE` records it (no truth series)."
        )
    text = f"● Recording to `{Path(snap.recording).name}`" if snap.recording else "Not recording."
    if snap.last_recording:
        text += f"  \nLast file: `{Path(snap.last_recording).name}`"
    return text


def playback(snap: Snapshot, name: str, t0: float, t1: float, cut_short: str | None = None) -> str:
    """The Playback folder's line for the recording ``name`` (times t0–t1); ``cut_short``:
    why the file ends early, if it does."""
    return (
        f"**Playback** of `{name}`  \n"
        f"t = {snap.t:.2f} s of {t0:.2f}–{t1:.2f} s · "
        f"{'playing' if snap.running else 'paused'}" + (f"  \n⚠ {cut_short}" if cut_short is not None else "")
    )


def hex_colour(rgb: tuple[int, int, int]) -> str:
    return "#" + "".join(f"{c:02x}" for c in rgb)
