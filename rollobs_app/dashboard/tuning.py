"""The Map tab: a tuning map over two keys of the live run's current settings
(``sweep.maps``), computed in the background in a worker process at a lower CPU
priority (the live run keeps its speed), drawn as an SVG heatmap, with a cell to
apply to the live run and the map's rows to download (the ``rollobs sweep`` table of
the same grid)."""

from __future__ import annotations

import html
import math
import os
import threading
import time
from collections.abc import Callable

import numpy as np

from ..errors import ScenarioError
from ..scenario import apply_variation
from ..scenario.runs import split_key, varied_key
from ..sweep.maps import (
    DEFAULT_SEEDS,
    MAP_METRICS,
    TuningMap,
    axis,
    check_keys,
    compute_map,
    current,
    default_range,
    map_key,
    map_keys,
    seed_axis,
)
from ..sweep.process import Cancelled, ProcessExecutor
from ..sweep.rows import sweep_csv_bytes
from .guard import hide_box, type_into, uuid_of
from .live import LiveRun
from .readouts import exact, fmt, hex_colour


def label(v: float) -> str:
    """A grid value as the cell lists name it: short where that is the value itself."""
    return fmt(v) if float(fmt(v)) == v else exact(v)


DEFAULT_X, DEFAULT_Y = "observer.Gamma", "observer.psi"
DEFAULT_POINTS = 12
APPLY_AS = ("restart with this cell", "from now")  # how *Apply* sets the cell's values
NICE = 10  # the workers' CPU priority below the server's
# viridis, five stops: the smaller (better) a value, the darker its cell
STOPS = np.array([[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]], float)
NO_VALUE = "#b8b8b8"  # hatched: did not converge, or did not finish
NO_VALUE_SAID = "no value (θ̂ did not converge, or the run did not finish)"
WIDTH, LEFT, TOP, BAR = 300, 52, 8, 14  # px: the cells' width in all, the margins, the colour bar
TICK_GAP = 34  # px at least between two tick labels


def _clicks(box: str) -> str:
    """The page snippet that makes the map's cells clickable: a click on a ``data-cell``
    rect types its "i,j" into the text box ``box`` (its label's ``for``), as a user would
    (React's value setter and an input event), and the CSS that hides that box. It runs
    once per page, from an image's onerror (viser renders HTML with innerHTML, where a
    <script> does not run)."""
    js = (
        "if (!window.__rollobsMap) { window.__rollobsMap = 1; document.body.addEventListener('click', (e) => { "
        "const cell = e.target.closest && e.target.closest('[data-cell]'); if (!cell) return; "
        f"{type_into(box, 'cell.dataset.cell')}}}); }}"
    )
    hide = f"<style>{hide_box(box)}svg[aria-label='tuning map'] rect[data-cell] {{ cursor: pointer; }}</style>"
    return f'<img alt="" src="data:," style="display:none" onerror="{html.escape(js)}">{hide}'


def colour(u: float) -> str:
    """The colour of ``u`` ∈ [0, 1] on the five-stop scale."""
    x = min(max(u, 0.0), 1.0) * (len(STOPS) - 1)
    k = min(int(x), len(STOPS) - 2)
    c = STOPS[k] + (x - k) * (STOPS[k + 1] - STOPS[k])
    return hex_colour(tuple(int(round(v)) for v in c))


def _ticks(n: int, cell: int) -> list[int]:
    """The cells that get a tick label: at least TICK_GAP px apart, the first and last."""
    step = max(1, math.ceil(TICK_GAP / cell))
    picked = list(range(0, n, step))
    if picked[-1] != n - 1:
        picked[-1] = n - 1
    return picked


def _position(v: float, values, log: bool) -> float | None:
    """Where ``v`` falls on a map axis, in cells (0.5 = the first cell's centre)."""
    f = np.log10 if log else (lambda a: a)
    grid = f(np.asarray(values, float))
    if not grid[0] <= f(v) <= grid[-1]:
        return None
    return float(np.interp(f(v), grid, np.arange(len(grid)))) + 0.5


def heatmap_svg(
    m: TuningMap, *, selected: tuple[int, int] | None = None, mark: tuple[float, float] | None = None
) -> str:
    """The map as an SVG: cells coloured by value (log scale for a log metric), hatched
    where there is none, a colour bar, ticks in the keys' values, the ``selected`` cell
    (i, j) outlined, the best cell outlined dashed, and the current setting ``mark`` (x, y
    values) as a ring."""
    kx, ky, metric = map_key(m.x.key), map_key(m.y.key), MAP_METRICS[m.metric]
    nx, ny = len(m.x.values), len(m.y.values)
    cell = max(8, min(44, WIDTH // max(nx, ny)))  # px, square cells as wide as the panel allows
    v = np.log10(np.where(m.values > 0, m.values, np.nan)) if metric.log else m.values
    finite = v[np.isfinite(v)]
    lo, hi = (float(finite.min()), float(finite.max())) if len(finite) else (0.0, 1.0)
    span = hi - lo if hi > lo else 1.0
    w, h = nx * cell, ny * cell
    width, height = LEFT + w + 12 + BAR + 48, TOP + h + 46
    out = [
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}" '
        f'font-family="sans-serif" font-size="10" role="img" aria-label="tuning map">',
        '<defs><pattern id="rollobs-hatch" width="6" height="6" patternUnits="userSpaceOnUse" '
        f'patternTransform="rotate(45)"><rect width="6" height="6" fill="{NO_VALUE}"/>'
        '<line x1="0" y1="0" x2="0" y2="6" stroke="#808080" stroke-width="2"/></pattern>'
        '<linearGradient id="rollobs-bar" x1="0" y1="1" x2="0" y2="0">'
        + "".join(f'<stop offset="{k / 4:g}" stop-color="{colour(k / 4)}"/>' for k in range(5))
        + "</linearGradient></defs>",
    ]
    for j in range(ny):  # row j = y.values[j], drawn bottom-up
        y0 = TOP + (ny - 1 - j) * cell
        for i in range(nx):
            val = m.values[j, i]
            ok = bool(np.isfinite(v[j, i]))
            fill = colour((v[j, i] - lo) / span) if ok else "url(#rollobs-hatch)"
            said = fmt(val) if ok else NO_VALUE_SAID
            tip = f"{kx.label} = {fmt(m.x.values[i])}, {ky.label} = {fmt(m.y.values[j])}: {said}"
            out.append(
                f'<rect x="{LEFT + i * cell}" y="{y0}" width="{cell}" height="{cell}" fill="{fill}" '
                f'data-cell="{i},{j}"><title>{html.escape(tip)}</title></rect>'
            )
    best = m.best()
    if best is not None and best != selected:  # the best cell stays outlined, dashed, beside the chosen one
        i, j = best
        out.append(
            f'<rect x="{LEFT + i * cell + 1}" y="{TOP + (ny - 1 - j) * cell + 1}" width="{cell - 2}" '
            f'height="{cell - 2}" fill="none" stroke="#000" stroke-width="1.5" stroke-dasharray="3 2" '
            f'data-best="{i},{j}"><title>the best cell</title></rect>'
        )
    if selected is not None:
        i, j = selected
        out.append(
            f'<rect x="{LEFT + i * cell + 1}" y="{TOP + (ny - 1 - j) * cell + 1}" width="{cell - 2}" '
            f'height="{cell - 2}" fill="none" stroke="#000" stroke-width="2" data-selected="{i},{j}"/>'
        )
    if mark is not None:
        px, py = _position(mark[0], m.x.values, kx.log), _position(mark[1], m.y.values, ky.log)
        if px is not None and py is not None:
            cx, cy = LEFT + px * cell, TOP + h - py * cell
            out.append(
                f'<circle cx="{cx:.1f}" cy="{cy:.1f}" r="5" fill="none" stroke="#fff" stroke-width="2.5"/>'
                f'<circle cx="{cx:.1f}" cy="{cy:.1f}" r="5" fill="none" stroke="#d23c3c" stroke-width="1.2" '
                f'data-mark="1"><title>the live run\'s setting</title></circle>'
            )
    for i in _ticks(nx, cell):
        x = LEFT + (i + 0.5) * cell
        out.append(f'<text x="{x}" y="{TOP + h + 12}" text-anchor="middle">{fmt(m.x.values[i], 2)}</text>')
    for j in _ticks(ny, cell):
        y = TOP + h - (j + 0.5) * cell + 3
        out.append(f'<text x="{LEFT - 4}" y="{y}" text-anchor="end">{fmt(m.y.values[j], 2)}</text>')
    out.append(
        f'<text x="{LEFT + w / 2}" y="{TOP + h + 28}" text-anchor="middle" font-size="11">'
        f"{html.escape(kx.label)}</text>"
    )
    out.append(
        f'<text transform="translate(11,{TOP + h / 2}) rotate(-90)" text-anchor="middle" font-size="11">'
        f"{html.escape(ky.label)}</text>"
    )
    bx = LEFT + w + 12
    out.append(f'<rect x="{bx}" y="{TOP}" width="{BAR}" height="{h}" fill="url(#rollobs-bar)"/>')
    for k in range(3):
        u = k / 2
        t = lo + u * span
        label = fmt(10.0**t if metric.log else t, 2)
        out.append(f'<text x="{bx + BAR + 3}" y="{TOP + h - u * h + 3}">{label}</text>')
    out.append(
        f'<rect x="{LEFT}" y="{TOP + h + 34}" width="10" height="10" fill="url(#rollobs-hatch)"/>'
        f'<text x="{LEFT + 14}" y="{TOP + h + 43}">no value (not converged, or not finished)</text></svg>'
    )
    return "".join(out)


def executor(report: Callable[[str], None] | None = None) -> ProcessExecutor:
    """The map's workers: one per core but one (the live run keeps its core), niced."""
    return ProcessExecutor(workers=max(1, (os.cpu_count() or 2) - 1), nice=NICE, report=report)


class MapTab:
    """Builds the Map tab's controls where the gui is placing elements; ``stop()``
    cancels a computation in progress. ``notify(title, body, color)`` reaches every
    page."""

    def __init__(self, gui, live: LiveRun, notify: Callable[[str, str, str], None]) -> None:
        self.live, self.notify = live, notify
        self.map: TuningMap | None = None
        self._executor: ProcessExecutor | None = None
        self._thread: threading.Thread | None = None
        keys = map_keys(live.loaded)
        labels = [k.label for k in keys.values()]
        self._key_of = {k.label: k.key for k in keys.values()}
        self._metric_of = {m.label: m.name for m in MAP_METRICS.values()}
        gui.add_markdown(
            "A grid of runs of the current settings from t = 0, two keys varied; "
            "each cell coloured by the figure of merit chosen."
        )
        self.axes = {}
        for name, key in (("Horizontal", DEFAULT_X), ("Vertical", DEFAULT_Y)):
            dd = gui.add_dropdown(name, labels, initial_value=map_key(key).label)
            lo = gui.add_number(f"{name}: from", 1.0)
            hi = gui.add_number(f"{name}: to", 2.0)
            log = gui.add_checkbox(f"{name}: log spacing", map_key(key).log)
            n = gui.add_number(f"{name}: points", DEFAULT_POINTS, min=2, max=64, step=1)
            self.axes[name] = (dd, lo, hi, log, n)
            dd.on_update(lambda e, name=name: self._defaults(name))
            self._defaults(name)
        self.metric_dd = gui.add_dropdown(
            "Figure of merit", list(self._metric_of), initial_value=next(iter(self._metric_of))
        )
        self.seeds = gui.add_number(
            "Noise seeds K",
            DEFAULT_SEEDS,
            min=2,
            max=32,
            step=1,
            visible=False,
            hint="Runs per cell, each with its own sensor noise (seeds from the "
            "scenario's run.seed on); the cell is their mean",
        )
        self.metric_dd.on_update(
            lambda e: setattr(self.seeds, "visible", MAP_METRICS[self._metric_of[self.metric_dd.value]].seeds)
        )
        self.horizon = gui.add_number(
            "Horizon [s]",
            float(live.latest.scenario.run.duration),
            min=0.1,
            max=3600.0,
            hint="Each run goes from t = 0 to here (default: the scenario's end)",
        )
        self.compute_btn = gui.add_button(
            "Compute map", hint="In a worker process at a lower CPU priority: the live run keeps its speed"
        )
        self.compute_btn.on_click(lambda e: self.start())
        self.cancel_btn = gui.add_button("Cancel", color="red", visible=False)
        self.cancel_btn.on_click(lambda e: self.cancel())
        self.progress = gui.add_progress_bar(0.0, visible=False, animated=True)
        self.status_md = gui.add_markdown("")
        self.map_html = gui.add_html("", visible=False)
        # a click on a cell: the page's snippet (``CLICKS``) types "i,j" into this box, which
        # the page's CSS hides (viser 1.1's HTML has no click callback)
        self.clicked = gui.add_text("Map cell clicked", initial_value="")
        self.clicked.on_update(self._on_click)
        gui.add_html(_clicks(uuid_of(self.clicked)))
        self.cell_x = gui.add_dropdown("Cell: horizontal", ["–"], visible=False)
        self.cell_y = gui.add_dropdown("Cell: vertical", ["–"], visible=False)
        for dd in (self.cell_x, self.cell_y):
            dd.on_update(lambda e: self._draw())
        self.cell_md = gui.add_markdown("", visible=False)
        self.apply_as = gui.add_dropdown(
            "Apply",
            APPLY_AS,
            initial_value=APPLY_AS[0],
            visible=False,
            hint="restart: the live run from t = 0 with the cell's values, so that the figure it "
            "predicts is seen; from now: the values from the current time on",
        )
        self.apply_btn = gui.add_button("Apply this cell to the live run", visible=False)
        self.apply_btn.on_click(lambda e: self.apply())
        self.export_btn = gui.add_button(
            "Export map (.csv)", color="gray", visible=False, hint="The rows `rollobs sweep` writes for this grid"
        )
        self.export_btn.on_click(self._on_export)

    # --- controls -------------------------------------------------------------------------
    def _on_click(self, event) -> None:
        """A cell clicked on the map ("i,j" from the page's snippet): the chosen cell."""
        m = self.map
        try:
            i, j = (int(k) for k in str(self.clicked.value).split(","))
        except ValueError:
            return
        if m is None or not (0 <= i < len(m.x.values) and 0 <= j < len(m.y.values)):
            return
        self.cell_x.value, self.cell_y.value = label(m.x.values[i]), label(m.y.values[j])
        self._draw()

    def _defaults(self, name: str) -> None:
        """A new key's range (``default_range``)."""
        dd, lo, hi, log, _ = self.axes[name]
        lo.value, hi.value, log.value = default_range(self.live.latest.scenario, self._key_of[dd.value])

    def _axis(self, name: str, base):
        dd, lo, hi, log, n = self.axes[name]
        return axis(base, self._key_of[dd.value], float(lo.value), float(hi.value), int(n.value), bool(log.value))

    def selected(self) -> tuple[int, int] | None:
        m = self.map
        if m is None:
            return None
        xs, ys = [label(v) for v in m.x.values], [label(v) for v in m.y.values]
        if self.cell_x.value not in xs or self.cell_y.value not in ys:  # (while the options change)
            return None
        return xs.index(self.cell_x.value), ys.index(self.cell_y.value)

    # --- the computation ------------------------------------------------------------------
    def start(self) -> None:
        """Compute the map the controls describe, in the background (``busy``)."""
        if self.busy:
            return
        sc = self.live.latest.scenario
        try:
            base = sc.edits({"run.duration": float(self.horizon.value)})
            x, y = self._axis("Horizontal", base), self._axis("Vertical", base)
            check_keys(x, y)
            metric = self._metric_of[self.metric_dd.value]
            k = len(seed_axis(base, int(self.seeds.value)).values) if MAP_METRICS[metric].seeds else 1  # checked now
        except ScenarioError as e:
            self.status_md.content = f"⚠ Not computed: {html.escape(str(e))}"
            return
        self._executor = executor(report=self._said)
        self._thread = threading.Thread(
            target=self._work, args=(base, x, y, metric, k), name="rollobs-map", daemon=True
        )
        self.compute_btn.visible, self.cancel_btn.visible = False, True
        self.progress.value, self.progress.visible = 0.0, True
        n = len(x.values) * len(y.values) * k
        self.status_md.content = f"Computing {n} runs of {fmt(base.run.duration)} s…"
        self._thread.start()

    def _said(self, note: str) -> None:
        """A worker's engine note (its first compilation: about a minute) on the page."""
        self.status_md.content = f"{self.status_md.content} · the worker is {html.escape(note)}"

    def _work(self, base, x, y, metric: str, k: int) -> None:
        t0, n = time.perf_counter(), len(x.values) * len(y.values) * k

        def progress(frac: float) -> None:
            self.progress.value = 100.0 * frac
            self.status_md.content = f"{round(frac * n)} of {n} runs · {time.perf_counter() - t0:.1f} s"

        try:
            m = compute_map(base, x, y, metric, seeds=k, executor=self._executor, progress=progress)
        except Cancelled:
            self.status_md.content = "Cancelled."
        except Exception as e:  # one line on the page; the server goes on
            self.status_md.content = f"⚠ The map failed: {html.escape(f'{type(e).__name__}: {e}')}"
        else:
            self.map = m
            wall = time.perf_counter() - t0
            missing = int(np.sum(~np.isfinite(m.values)))
            self.status_md.content = f"{n} runs in {wall:.1f} s" + (
                f"; {missing} cells without a value" if missing else ""
            )
            self._show_map()
        finally:
            self.progress.visible = False
            self.compute_btn.visible, self.cancel_btn.visible = True, False

    @property
    def busy(self) -> bool:
        """A map is being computed."""
        return self._thread is not None and self._thread.is_alive()

    def cancel(self) -> None:
        if self._executor is not None:
            self._executor.cancel()

    def stop(self) -> None:
        self.cancel()
        if self._thread is not None:
            self._thread.join(10.0)

    # --- the map ---------------------------------------------------------------------------
    def _show_map(self) -> None:
        m = self.map
        self.cell_x.options = [label(v) for v in m.x.values]
        self.cell_y.options = [label(v) for v in m.y.values]
        i, j = m.best() or (0, 0)
        self.cell_x.value, self.cell_y.value = self.cell_x.options[i], self.cell_y.options[j]
        for h in (
            self.map_html,
            self.cell_x,
            self.cell_y,
            self.cell_md,
            self.apply_as,
            self.apply_btn,
            self.export_btn,
        ):
            h.visible = True
        self._draw()

    def _draw(self, mark: tuple[float, float] | None = None) -> None:
        """The map with the selected cell, and the live setting (or ``mark``) ringed."""
        m, sel = self.map, self.selected()
        if m is None or sel is None:
            return
        sc = self.live.latest.scenario
        mark = mark or (current(sc, m.x.key), current(sc, m.y.key))
        self.map_html.content = heatmap_svg(m, selected=sel, mark=mark)
        i, j = sel
        v = m.values[j, i]
        metric = MAP_METRICS[m.metric]
        said = fmt(v) if np.isfinite(v) else NO_VALUE_SAID
        best = m.best()
        self.cell_md.content = (
            f"{html.escape(map_key(m.x.key).label)} = {label(m.x.values[i])}, "
            f"{html.escape(map_key(m.y.key).label)} = {label(m.y.values[j])}: "
            f"{html.escape(metric.label)} = {said}" + (" (the best cell)" if sel == best else "")
        )

    def apply(self) -> None:
        """The selected cell's values into the live run (the Tune controls follow)."""
        m, sel = self.map, self.selected()
        if m is None or sel is None:
            return
        i, j = sel
        variation = {m.x.key: m.x.values[i], m.y.key: m.y.values[j]}
        try:
            new = apply_variation(self.live.latest.scenario, variation)
        except ScenarioError as e:
            self.notify("Not applied", str(e), "yellow")
            return
        for key in dict.fromkeys(varied_key(split_key(k)[0]) for k in variation):
            value = new.value(key)
            self.live.edit(key, list(value) if isinstance(value, tuple) else value, follow=True)
        if self.apply_as.value == APPLY_AS[0]:  # the figure the cell predicts, seen: from t = 0
            self.live.restart()
        self._draw(mark=(m.x.values[i], m.y.values[j]))  # the live setting, once the edit is applied

    def _on_export(self, event) -> None:
        m = self.map
        if m is not None and event.client is not None:
            event.client.send_file_download("tuning-map.csv", sweep_csv_bytes(m.rows, m.keys), save_immediately=True)
