"""The six live uPlot charts of the dashboard's Plots panel: built once from a gui and
a first ``Snapshot``, then given new data from each snapshot (UI thread only), with
the faint traces of a pinned run."""

from __future__ import annotations

import contextlib
import dataclasses
import functools
from collections.abc import Iterator

import numpy as np
import viser.uplot as up

from ..models import base as columns
from .layout import Layout
from .live import Snapshot
from .readouts import fmt, hex_colour, rel_err, rel_theta_err

GREEN, PURPLE = hex_colour(columns.GREEN), hex_colour(columns.PURPLE)  # one palette, the models'
HEIGHT = 190  # px per chart: six share the panel
LECTURE_FONT = 14  # [px] tick and axis label text in lecture mode (legends and titles: lecture.CSS)
PADDING = (12, 10, 0, 0)  # px (top, right, bottom, left; 0: uPlot sizes it)

ALIGNS = ("run start", "friction change")  # what a pin lines up on (``Pin.shift``)
# [s] on a log, Y, Ŷ and Y − Ŷ are scaled without their first TRANSIENT s, the start transient:
# on the sample log Y2 is −10 020 m/s² at t = 0, −5 190 at 0.1 s, −930 at 0.3 s, then within
# [−445, 505] from 0.5 s on
TRANSIENT = 0.5
VARIANT_COLOURS = tuple(hex_colour(c) for c in columns.VARIANTS)


@dataclasses.dataclass(frozen=True)
class Pin:
    """A pinned run: its rows in its layout's ``pin_columns`` since its t = 0 (coarse,
    then the last ``MAX_WINDOW`` s at full rate), its last friction change, and a name
    for the page."""

    rows: np.ndarray
    t_change: float | None
    label: str
    layout: Layout

    @functools.cached_property
    def traces(self) -> dict[str, np.ndarray]:
        """The faint traces: each θ̂_i, ‖(X̃, z̃)‖, |θ̂ − θ|/|θ| and the innovations Y − Ŷ
        (by the measured column's name)."""
        c = {n: self.rows[:, i] for i, n in enumerate(self.layout.pin_columns)}
        col = lambda key: np.c_[tuple(c[n] for n in self.layout.names(key))]  # noqa: E731
        return {
            **{n: c[n] for n in self.layout.names("theta_hat")},
            "norm_err": c["norm_err"],
            "rel": rel_err(col("theta"), col("theta_hat")),
            **{y: c[y] - c[y_hat] for y, y_hat in _measured(self.layout)},
        }

    @property
    def t(self) -> np.ndarray:
        return self.rows[:, 0]

    def shift(self, snap: Snapshot, align: str) -> tuple[float, str]:
        """The time added to the pin's t to draw it under ``snap``, and how it lines
        up, in words. ``align``: the run start (both count from t = 0) or the last
        friction change of each (the run start while either has none)."""
        if align == ALIGNS[1]:
            if self.t_change is not None and snap.t_change is not None:
                return snap.t_change - self.t_change, (
                    f"on the friction change: the pinned run's, at t = "
                    f"{self.t_change:.2f} s, drawn at this run's, "
                    f"t = {snap.t_change:.2f} s"
                )
            which = "the pinned run" if self.t_change is None else "this run"
            return 0.0, f"on the run start: {which} has no friction change yet"
        return 0.0, "on the run start (both count from t = 0)"


def pin_of(rows: np.ndarray, t_change: float | None, start, edits: int, snap: Snapshot) -> Pin:
    """A ``Pin`` of ``rows`` (``snap.layout.pin_columns``) taken at ``snap``, named by its scenario,
    time and the gains it started with (``start``, its t = 0 scenario; ``edits`` since)."""
    label = f"{snap.scenario_name} at t = {snap.t:.2f} s"
    if start is not None:
        o = start.observer
        label += f", started with q = {fmt(o.q)}, ψ = {fmt(o.psi)}, Γ = {', '.join(fmt(g) for g in o.Gamma)}"
    if edits:
        label += f" ({edits} change{'s' if edits > 1 else ''} since)"
    return Pin(np.array(rows, float), t_change, label, snap.layout)


def _measured(lay: Layout) -> list[tuple[str, str]]:
    """(measured, predicted) column pairs: Y1 of each patch, then Y2's."""
    return list(zip(lay.names("Y1") + lay.names("Y2"), lay.names("Y1_hat") + lay.names("Y2_hat")))


PIN_ALPHA = 0.45  # a pin's traces: their colour's at this opacity, thick and dotted


def faint(rgb) -> str:
    """A pin's trace colour: ``rgb`` at ``PIN_ALPHA`` (``UNPINNED_CSS`` finds it by that)."""
    return f"rgba({rgb[0]},{rgb[1]},{rgb[2]},{PIN_ALPHA})"


def _pin(label: str, stroke: str) -> up.Series:
    """A pin's trace: thick and dotted, so that it shows on a crowded chart under the live ones."""
    s = up.Series(label=label, stroke=stroke, width=3.0)
    s["dash"] = (1.5, 4)
    return s


FAINT_PURPLE, FAINT_GREEN = faint(columns.PURPLE), faint(columns.GREEN)


def _states(lay: Layout) -> list[tuple[str, str, str, str]]:
    """Each state's (column, its estimate's, the legend's name, unit): ``v_y true`` is
    named v_y, its estimate v̂_y."""
    by = lay.model.by_name
    out = []
    for name, hat in zip(lay.names("X"), lay.names("X_hat")):
        base = by[name].label.removesuffix(" true")
        out.append((name, hat, base, by[name].unit))
    return out


def _hat(name: str) -> str:
    """``name`` with a hat on its first letter: v_y → v̂_y."""
    return name[:1] + "\u0302" + name[1:]


class Plots:
    """``Plots(gui, snap)`` adds the six charts (in this order) where the gui is
    placing elements; ``update(snap, pin)`` gives them the snapshot's data. Their
    series are the snapshot's model's: a θ̂ per contact patch, a trace per state, the
    measurements and profiles of each patch, in the patch's colours."""

    NAMES = ("theta", "state", "err", "pe", "y", "prof")  # the charts, in order
    LOG_NAMES = ("theta", "state", "err", "pe", "y", "measured", "prof")  # on a log

    def __init__(
        self, gui, snap: Snapshot, height: int = HEIGHT, containers: tuple = (), lecture: bool = False
    ) -> None:
        """``containers``: viser tabs to spread the charts over, in order; none: where
        the gui is placing elements. ``lecture``: text at ``LECTURE_FONT`` px, with the
        room it needs, for a projector."""
        self._gui, self._cols = gui, containers or (contextlib.nullcontext(),)
        self._only: tuple[str, ...] | None = None  # the charts shown (``show_only``; None: all)
        self.layout = lay = snap.layout
        patches = lay.model.patches
        colour = [hex_colour(p.color) for p in patches]
        hat = [hex_colour(p.hat_color) for p in patches]
        fainter = [faint(p.color) for p in patches]
        nz = len(patches)
        num = (lambda i: str(i + 1)) if nz > 1 else (lambda i: "")  # θ1, θ2; one patch: θ
        where = [f" {p.name}" for p in patches]
        font = {"font": f"{LECTURE_FONT}px sans-serif", "labelFont": f"bold {LECTURE_FONT}px sans-serif"}
        # uPlot's axis sizes are px; its default (50) clips "−10,000" at 14 px
        x_room = dict(labelSize=24, labelGap=2, size=40, **font) if lecture else dict(labelSize=16, labelGap=0, size=34)
        y_room = dict(size=70, labelSize=24, **font) if lecture else {}

        def Y(**kw) -> up.Axis:  # noqa: N802 (a y axis, sized for its text)
            return up.Axis(**kw, **y_room)

        x = up.Scale(time=False, auto=True)
        axis_t = up.Axis(label="t [s]", **x_room)  # compact: six plots share the panel
        t_ = up.Series(label="t")
        common = dict(legend=up.Legend(show=True, live=False), height=height)
        # each chart: its series, which of them a log keeps (the truth's go), its own options
        states = _states(lay)
        u1, u2 = _unit(lay, "Y1"), _unit(lay, "Y2")
        w = snap.scenario.run.pe_window  # [s] the PE level's window
        near_zero = np.all(np.abs(np.asarray(snap.scenario.initial.X, float)) < 1.0)
        charts = {
            "theta": (
                (
                    t_,
                    *(
                        s
                        for i in range(nz)
                        for s in (_s(f"θ{num(i)}", colour[i], 1.2, (6, 4)), _s(f"θ̂{num(i)}", colour[i], 2))
                    ),
                    *(_pin(f"pinned θ̂{num(i)}", fainter[i]) for i in range(nz)),
                ),
                (0, *range(2, 2 * nz + 1, 2), *range(2 * nz + 1, 3 * nz + 1)),
                dict(
                    title="θ̂ against θ  (larger θ = more slippery)",
                    scales={"x": x, "y": up.Scale(auto=True)},
                    axes=(axis_t, Y(label="θ")),
                ),
            ),
            "state": (
                (
                    t_,
                    *(
                        s
                        for (_, _, name, _), c in zip(
                            states, (hex_colour(lay.model.by_name[n].color) for n, *_ in states)
                        )
                        for s in (_s(name, c), _s(_hat(name), c, 1.5, (5, 3)))
                    ),
                ),
                tuple(range(0, 2 * len(states) + 1, 2)),
                dict(
                    title=" and ".join(f"{name} [{unit}]" if unit else name for *_, name, unit in states)
                    + (" against their estimates" if len(states) > 1 else " against its estimate"),
                    scales={
                        "x": x,
                        "y": up.Scale(auto=True, **({"range": at_least(-0.05, 0.05)} if near_zero else {})),
                    },
                    axes=(axis_t, Y()),
                ),
            ),
            "err": (
                (
                    t_,
                    _s("‖(X̃, z̃)‖", PURPLE, 2),
                    _s("|θ̂−θ|/|θ|", GREEN, 2),
                    _pin("pinned ‖(X̃, z̃)‖", FAINT_PURPLE),
                    _pin("pinned |θ̃|/|θ|", FAINT_GREEN),
                ),
                (0, 1, 2),
                dict(
                    title="Errors, log₁₀ (−3 = 0.001)",
                    scales={"x": x, "y": up.Scale(auto=True)},
                    axes=(axis_t, Y(label="log₁₀")),
                ),
            ),
            "pe": (
                (t_, _s("PE level", GREEN, 2, scale="pe"), _s("V(t)", PURPLE, 2, scale="V")),
                (0, 1),
                dict(
                    title=f"PE level over the last {w:g} s (left) and Lyapunov V(t) (right, log₁₀)",
                    scales={"x": x, "pe": up.Scale(auto=True, range=at_least(0.0, 0.01)), "V": up.Scale(auto=True)},
                    axes=(
                        axis_t,
                        Y(scale="pe", label="PE"),
                        Y(scale="V", side=1, label="log₁₀ V", grid={"show": False}),
                    ),
                ),
            ),
            "y": (
                (
                    t_,
                    *(_s(f"Y1{where[i]}", colour[i], scale="y1") for i in range(nz)),
                    *(_s(f"Y2{where[i]}", colour[i], 1.2, (5, 3), scale="y2") for i in range(nz)),
                ),
                None,
                dict(
                    title=f"Measurements Y1 [{u1}] (left, solid), Y2 [{u2}] (right, dashed)",
                    scales={"x": x, "y1": up.Scale(auto=True), "y2": up.Scale(auto=True)},
                    axes=(axis_t, Y(scale="y1"), Y(scale="y2", side=1, grid={"show": False})),
                ),
            ),
            "prof": (
                (
                    up.Series(label="ξ"),
                    *(
                        s
                        for i in range(nz)
                        for s in (_s(f"z{where[i]}", colour[i], 2), _s(f"ẑ{where[i]}", hat[i], 2, (5, 3)))
                    ),
                ),
                tuple(range(0, 2 * nz + 1, 2)),
                dict(
                    title="Bristle profiles z(ξ), ẑ(ξ) now [mm]",
                    scales={"x": up.Scale(time=False, auto=True)},
                    axes=(up.Axis(label="ξ (0 = leading edge, 1 = trailing)", **x_room), Y()),
                ),
            ),
        }
        # on a measurement log there is no truth: its series hide, the errors give way to
        # the innovation, and the titles say so. These are six other charts, shown in place
        # of the first (viser 1.1 keeps a chart's x range relative to its data across a
        # change of title or series, and a page opened later draws it on [0, 100])
        self._kept = {name: kept for name, (_, kept, _) in charts.items() if kept is not None}
        self._live_series = {name: len(series) for name, (series, _, _) in charts.items()}
        keep = lambda name: tuple(charts[name][0][i] for i in self._kept[name])  # noqa: E731
        innovation = tuple(
            _s(f"Y{k} − Ŷ{k}{where[i]}", colour[i], 1.5 if k == 1 else 1.2, None if k == 1 else (5, 3), scale=f"i{k}")
            for k in (1, 2)
            for i in range(nz)
        )
        pinned = tuple(
            _pin(f"pinned Y{k} − Ŷ{k}{where[i]}", fainter[i]) | {"scale": f"i{k}"} for k in (1, 2) for i in range(nz)
        )
        clipped = f"(the first {TRANSIENT:g} s clipped to the range of the rest)"
        y_axes = lambda a, b: (axis_t, Y(scale=a), Y(scale=b, side=1, grid={"show": False}))  # noqa: E731
        hats = " and ".join(f"{_hat(name)} [{unit}]" if unit else _hat(name) for *_, name, unit in states)
        on_log = {
            "theta": ("θ̂ on the log (a log holds no true θ)", keep("theta"), {}),
            "state": (f"{hats} on the log (no truth)", keep("state"), {}),
            "err": (
                "Innovation, log₁₀: measured − predicted by the observer",
                (t_, _s(f"‖Y1 − Ŷ1‖ [{u1}]", PURPLE, 2), _s(f"‖Y2 − Ŷ2‖ [{u2}]", GREEN, 2)),
                {},
            ),
            "pe": (
                f"PE level over the last {w:g} s (V needs the truth: not on a log)",
                keep("pe"),
                {
                    "axes": (axis_t, Y(scale="pe", label="PE")),
                    "scales": {"x": x, "pe": charts["pe"][2]["scales"]["pe"]},
                },
            ),
            "y": (
                f"Innovation Y − Ŷ: Y1 [{u1}] (left, solid), Y2 [{u2}] (right, dashed) {clipped}",
                (t_, *innovation, *pinned),
                {"scales": {"x": x, "i1": up.Scale(auto=True), "i2": up.Scale(auto=True)}, "axes": y_axes("i1", "i2")},
            ),
            "measured": (
                f"Measured Y1 (left) and Y2 (right, dashed) against the observer's Ŷ (orange) {clipped}",
                (
                    *charts["y"][0],
                    *(_s(f"Ŷ1{where[i]}", hat[i], scale="y1") for i in range(nz)),
                    *(_s(f"Ŷ2{where[i]}", hat[i], 1.2, (5, 3), scale="y2") for i in range(nz)),
                ),
                {},
            ),
            "prof": ("Bristle profile ẑ(ξ) now [mm] (no truth on a log)", keep("prof"), {}),
        }
        e, xi = np.zeros(2), np.asarray(snap.xi, float)
        first = lambda name: xi if name == "prof" else e  # noqa: E731
        specs = [(((first(n),) * len(series), series), {**kw, **common}) for n, (series, _, kw) in charts.items()]
        log_specs = []
        for name, (title, series, kw) in on_log.items():
            own = charts.get(name, charts["y"])[2]  # Y against Ŷ: the measurement chart's axes
            log_specs.append((((first(name),) * len(series), series), {**own, **common, **kw, "title": title}))
        self._specs = {False: specs, True: log_specs}
        self._sets: dict[tuple, tuple] = {}  # (on a log, the variants' names) → its six charts
        self._key: tuple = ()
        self._use((False, ()))

    def _use(self, key: tuple[bool, tuple[str, ...]]) -> None:
        """Show the charts for a run on a log or on the simulated plant, with these
        observer variants (made the first time they are needed, where the first were put;
        the variants' traces follow the pins' in the θ̂ and error charts)."""
        if key not in self._sets:
            on_log, names = key
            nz = self.layout.nz
            num = (lambda i: str(i + 1)) if nz > 1 else (lambda i: "")
            specs = [list(spec) for spec in self._specs[on_log]]
            for k, extra in (
                (
                    0,
                    [(f"{n}: θ̂{num(i)}", c, 2.0, i) for n, c in zip(names, VARIANT_COLOURS) for i in range(nz)],
                ),
                (
                    2,
                    [
                        (f"{n}: {'‖Y1 − Ŷ1‖' if on_log else '‖(X̃, z̃)‖'}", c, 2.0, 0)
                        for n, c in zip(names, VARIANT_COLOURS)
                    ],
                ),
            ):
                (data, series), kw = specs[k]
                # a variant's patches told apart by dash (the first solid), as the main's by colour
                series = (*series, *(_s(label, c, w, (6, 3) if patch else None) for label, c, w, patch in extra))
                specs[k] = (((data[0],) * len(series), series), kw)
            made = []
            for args, kw in specs:
                with self._cols[len(made) * len(self._cols) // len(specs)]:  # room above the top tick label
                    made.append(self._gui.add_uplot(*args, padding=PADDING, **kw))
            self._sets[key] = tuple(made)
        for which, charts in self._sets.items():
            for name, h in zip(self.LOG_NAMES if which[0] else self.NAMES, charts):
                h.visible = which == key and (self._only is None or name in self._only)
        self.handles = self._sets[key]
        self.charts = dict(zip(self.LOG_NAMES if key[0] else self.NAMES, self.handles))
        self.theta, self.state, self.err, self.pe, self.y, self.prof = (self.charts[n] for n in self.NAMES)
        self.measured = self.charts.get("measured")  # on a log: Y against Ŷ (``y`` is the innovation)
        self._key = key

    def show_only(self, names: tuple[str, ...] | None) -> None:
        """Show only the charts ``names`` (of ``NAMES``; None: all six)."""
        self._only = None if names is None else tuple(names)
        self._use(self._key)

    def __iter__(self) -> Iterator:
        return iter(self.handles)

    def __len__(self) -> int:
        return len(self.handles)

    def __getitem__(self, i: int):
        return self.handles[i]

    def update(self, snap: Snapshot, pin: Pin | None = None, shift: float = 0.0) -> None:
        """Each chart's data from ``snap``; the faint traces from ``pin``, its times
        moved by ``shift`` (None: they hide under the live ones)."""
        lay = self.layout
        w = snap.window
        t = w[:, 0]
        on_log = not snap.truth  # a run on a measured log, or its recording
        key = (on_log, snap.variants)
        if key != self._key:
            self._use(key)
        n = len(lay.columns)
        if on_log:  # the truth's series are dropped below; the errors' stand-ins are the innovation's
            stand_in = {"norm_err": "innovation_Y1", "rel": "innovation_Y2"}
            w = np.column_stack([w, _innovation(lay, w, 1), _innovation(lay, w, 2)])
        else:
            stand_in = {}
        cols = {**lay.col, "innovation_Y1": n, "innovation_Y2": n + 1}
        c = lambda name: w[:, cols[stand_in.get(name, name)]]  # noqa: E731
        rel = c("rel") if on_log else rel_theta_err(snap)
        pairs = _measured(lay)
        theta, theta_hat = lay.names("theta"), lay.names("theta_hat")
        now = {**{h: c(h) for h in theta_hat}, "norm_err": c("norm_err"), "rel": rel}
        now.update({y: c(y) - c(y_hat) for y, y_hat in pairs})  # the innovation (a pin's, on a log)

        def pinned(k):
            # outside the pinned run's time range the faint trace hides under the live one
            # (uPlot's auto-range does not survive NaN)
            if pin is None or len(pin.t) < 2:
                return now[k]
            tp = pin.t + shift
            inside = (t >= tp[0]) & (t <= tp[-1])
            return np.where(inside, np.interp(t, tp, pin.traces[k]), now[k])

        vw, nz = snap.variant_window, lay.nz  # each variant's θ̂_i and ‖(X̃, z̃)‖ (on a log ‖Y1 − Ŷ1‖)
        variant = lambda j: [vw[:, (nz + 1) * i + j] for i in range(len(snap.variants))]  # noqa: E731
        data = {
            "theta": (
                t,
                *(c(n) for pair in zip(theta, theta_hat) for n in pair),
                *(pinned(h) for h in theta_hat),
                *(a for i in range(len(snap.variants)) for a in (vw[:, (nz + 1) * i + j] for j in range(nz))),
            ),
            "state": (t, *(c(n) for pair in zip(lay.names("X"), lay.names("X_hat")) for n in pair)),
            "err": (
                t,
                _log(c("norm_err")),
                _log(rel),
                _log(pinned("norm_err")),
                _log(pinned("rel")),
                *(_log(a) for a in variant(nz)),
            ),
            "pe": (t, c("pe_level"), _log(c("pe_level") if on_log else c("lyapunov_V"))),
            "y": (t, *(c(n) for n in lay.names("Y1") + lay.names("Y2"))),
        }
        z = snap.z_hat if on_log else snap.z
        mm = 1e3 * np.stack([a for i in range(nz) for a in (z[i], snap.z_hat[i])])  # readable ticks: -1.2, not -0
        data["prof"] = (snap.xi, *mm)
        if on_log:
            for name, kept in self._kept.items():  # the live layout's own series; the variants' follow
                d = data[name]
                data[name] = (*(d[i] for i in kept), *d[self._live_series[name] :])
            late = t >= TRANSIENT  # after the observer's start transient (a log's run starts at t = 0)
            late = late if late.any() else np.ones_like(late)
            innovation, pinned_innovation = [now[y] for y, _ in pairs], [pinned(y) for y, _ in pairs]
            data["y"] = (t, *_scaled_late(innovation, late, 2), *_scaled_late(pinned_innovation, late, 2))
            y1 = _scaled_late([c(n) for n in lay.names("Y1") + lay.names("Y1_hat")], late, 1)
            y2 = _scaled_late([c(n) for n in lay.names("Y2") + lay.names("Y2_hat")], late, 1)
            data["measured"] = (t, *y1[:nz], *y2[:nz], *y1[nz:], *y2[nz:])
        for name, d in data.items():
            self.charts[name].data = d


def _unit(lay: Layout, key: str) -> str:
    """The unit of the model's array ``key`` (its first column's)."""
    names = lay.names(key)
    return lay.model.by_name[names[0]].unit if names else ""


def _scaled_late(series: list[np.ndarray], late: np.ndarray, groups: int) -> list[np.ndarray]:
    """``series`` in ``groups`` equal groups (each on one scale), each group's values
    outside the range of its ``late`` rows clipped into it: uPlot then scales a chart to
    its data after the observer's start transient, which stays drawn, at the edge."""
    out = []
    size = len(series) // groups
    for g in range(groups):
        group = series[g * size : (g + 1) * size]
        values = np.concatenate([a[late] for a in group]) if group else np.zeros(0)
        values = values[np.isfinite(values)]  # (a recording without Ŷ has none of them)
        if values.size:
            out += [np.clip(a, values.min(), values.max()) for a in group]
        else:
            out += list(group)
    return out


def at_least(lo: float, hi: float) -> dict:
    """A uPlot range config: the data's own range (padded 10 %), widened to hold
    [lo, hi] (uPlot's "soft" limits, mode 1). Flat data keep a sensible scale: zero
    shows as [lo, hi], not as uPlot's 0 to 100."""
    return {"min": {"pad": 0.1, "soft": lo, "mode": 1}, "max": {"pad": 0.1, "soft": hi, "mode": 1}}


def _dashed(stroke: str) -> str:
    """The colour a dashed series is drawn in: ``stroke`` with its blue channel one
    unit off (the same to the eye), which ``LEGEND_CSS`` finds in the legend marker's
    inline style to draw the marker dashed (uPlot has one marker style per legend)."""
    r, g, b = (int(stroke[k : k + 2], 16) for k in (1, 3, 5))
    return f"#{r:02x}{g:02x}{b ^ 1:02x}"


def _rgb(hex_colour: str) -> str:
    return "rgb(" + ", ".join(str(int(hex_colour[k : k + 2], 16)) for k in (1, 3, 5)) + ")"


def _s(label: str, stroke: str, width: float = 1.5, dash: tuple | None = None, scale: str | None = None) -> up.Series:
    if dash:
        stroke = _dashed(stroke)
    s = up.Series(label=label, stroke=stroke, width=width)
    if dash:
        s["dash"] = dash
    if scale:
        s["scale"] = scale
    return s


# the legends' markers are short lines, dashed for dashed series (the page's CSS,
# Dashboard._style), as the lines they name
LEGEND_CSS = (
    ".u-legend .u-marker { width: 20px !important; height: 0 !important; border-width: 2.5px 0 0 0 "
    "!important; background: none !important; vertical-align: middle; } "
    + ", ".join(
        f'.u-legend .u-marker[style*="{_rgb(_dashed(hex_colour(c)))}"]' for c in (*columns.PALETTE, *columns.VARIANTS)
    )
    + " { border-top-style: dashed !important; }"
)


# while nothing is pinned, the legends do not list the pin's (faint) series
UNPINNED_CSS = f'<style>.u-legend .u-series:has(.u-marker[style*="{PIN_ALPHA})"]) {{ display: none; }}</style>'


def _innovation(lay: Layout, w: np.ndarray, k: int) -> np.ndarray:
    """‖Y_k − Ŷ_k‖ over the patches, row by row of ring rows ``w``."""
    return np.linalg.norm(w[:, lay.idx(f"Y{k}")] - w[:, lay.idx(f"Y{k}_hat")], axis=1)


def _log(a: np.ndarray) -> np.ndarray:
    """log₁₀ for a log-scale plot (uPlot's own log axes label small values as 0). Zeros
    (log₁₀ −∞) are drawn at the data's own smallest positive value, so that a V of 1e-18
    shows at −18, not at a floor that reads as a stuck signal."""
    a = np.asarray(a, float)
    positive = a[np.isfinite(a) & (a > 0)]
    return np.log10(np.maximum(a, positive.min() if positive.size else 1e-14))
