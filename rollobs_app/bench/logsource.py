"""``rollobs bench`` section 4e: the dashboard on a long measurement log (issue 14: a
log of ≥ 10 min at 1 kHz stays responsive, no page stall over 200 ms on a slider edit,
measured on the server side).

The log is the paper's run for 10 min (``--quick``: 30 s), its δ, Y1, Y2 at 1 kHz,
written as CSV. The dashboard opens it (``Dashboard(log=...)``) with one headless
Chromium page, plays at 1× from 60 s into the log (reached by a seek, flat out), and
takes Γ edits as a slider callback sends them (``LiveRun.edit``), 250–500 ms apart.
On the server, each frame the UI thread pushes to the page is time-stamped: an edit's
latency runs to the first frame whose settings hold it; a stall is the longest time
between two frames while the log plays. Then a seek back to 10 s (a checkpoint, then at
most 1 s of log flat out), to its first frame.
"""

from __future__ import annotations

import random
import statistics
import tempfile
import time
from pathlib import Path

from .registry import Table, Timing, section


def _log_file(path: Path, seconds: float) -> None:
    """The paper's run for ``seconds``, its log columns at 1 kHz, as CSV (stepped by the
    core's driver: a scenario caps its output at 500 000 samples)."""
    from ..core.driver import run
    from ..core.simulation import Simulation
    from ..io.export import write_csv
    from ..scenario import load, resolve

    problem = load(resolve("paper_mu_split")).problem()
    traj = run(Simulation(problem), seconds, output_every=round(1e-3 / problem.dt), fields=("U", "Y1", "Y2"))[0]
    write_csv(
        path,
        {
            "t": traj.t,
            **{
                f"{k}_{i + 1}": traj.data[key][:, i]
                for k, key in (("delta", "U"), ("Y1", "Y1"), ("Y2", "Y2"))
                for i in range(2)
            },
        },
    )


class _Frames:
    """The UI thread's frames, time-stamped as they are pushed (``Dashboard.show``)."""

    def __init__(self, dash) -> None:
        self.stamps: list[tuple[float, object]] = []
        show = dash.show

        def stamped(snap) -> None:
            show(snap)
            self.stamps.append((time.perf_counter(), snap))

        dash.show = stamped

    def first(self, after: float, pred, timeout: float = 10.0) -> float | None:
        """The time of the first frame pushed after ``after`` that satisfies ``pred``."""
        deadline = time.perf_counter() + timeout
        while time.perf_counter() < deadline:
            for t, snap in list(self.stamps):
                if t >= after and pred(snap):
                    return t
            time.sleep(0.005)
        return None


@section("log", order=45)
def log_rows(ctx) -> list[Table]:
    from .browser import free_port, launch, open_page, unavailable

    title = "4e. Dashboard on a measurement log: responsiveness"
    reason = unavailable()
    if reason:
        return [Table(key="log_source", title=title, columns=["figure"], rows=[], notes=[f"not measured: {reason}"])]
    from playwright.sync_api import sync_playwright

    from ..dashboard.app import Dashboard
    from ..io.logs import read_log

    seconds = 30.0 if ctx.quick else 600.0
    start = 10.0 if ctx.quick else 60.0
    changes = 3 if ctx.quick else 15
    rows, edit_ms, gaps_ms = [], [], []
    with tempfile.TemporaryDirectory(prefix="rollobs-bench-log-") as tmp:
        path = Path(tmp) / "long_log.csv"
        t0 = time.perf_counter()
        _log_file(path, seconds)
        made = time.perf_counter() - t0
        t0 = time.perf_counter()
        read_log(path)
        read = time.perf_counter() - t0
        ctx.log(
            f"log source: a {seconds / 60:g} min log at 1 kHz, {path.stat().st_size / 1e6:.0f} MB, "
            f"made in {made:.1f} s, read in {read:.1f} s"
        )
        dash = Dashboard("paper_mu_split", port=free_port(), running=False, log=path).start()
        frames = _Frames(dash)
        try:
            with sync_playwright() as p:
                browser = launch(p)
                try:
                    open_page(browser, dash)
                    t0 = time.perf_counter()
                    dash.live.seek(start)
                    if frames.first(t0, lambda s: abs(s.t - start) < 1e-6, timeout=600.0) is None:
                        raise RuntimeError(f"the log source did not reach t = {start:g} s")
                    reach = time.perf_counter() - t0
                    dash.live.run()
                    time.sleep(1.0)
                    playing_from = time.perf_counter()
                    gamma = dash.live.latest.scenario.observer.Gamma[0]
                    for i in range(changes):
                        value = gamma * (1.5 if i % 2 == 0 else 1.0)
                        sent = time.perf_counter()
                        dash.live.edit("observer.Gamma", [value, value])
                        shown = frames.first(sent, lambda s, v=value: s.scenario.observer.Gamma[0] == v)
                        if shown is None:
                            raise RuntimeError("an edit on the log never reached the page")
                        edit_ms.append(1e3 * (shown - sent))
                        time.sleep(random.uniform(0.25, 0.5))
                    played = [t for t, s in frames.stamps if t >= playing_from]
                    gaps_ms = [1e3 * (b - a) for a, b in zip(played, played[1:])]
                    t_log, target = dash.live.latest.t, 2.0 if ctx.quick else start - 50.0
                    t0 = time.perf_counter()
                    dash.live.seek(target)
                    back = frames.first(t0, lambda s: target - 1e-9 <= s.t < t_log - 1.0, timeout=60.0)
                    seek_back = (back - t0) if back is not None else float("nan")
                finally:
                    browser.close()
        finally:
            dash.stop()
    ctx.log(
        f"  slider edit → frame on the page: median {statistics.median(edit_ms):.0f} ms, "
        f"max {max(edit_ms):.0f} ms; longest time between frames {max(gaps_ms):.0f} ms"
    )
    rows = [
        {"figure": "the log", "value": f"{seconds / 60:g} min at 1 kHz ({int(seconds * 1000) + 1} rows)"},
        {"figure": "reading it (rollobs_app.io.logs)", "value": f"{read:.1f} s"},
        {
            "figure": f"seek to t = {start:g} s from the start (flat out)",
            "value": f"{reach:.1f} s ({start / reach:.2g}× real time)",
        },
        {
            "figure": f"slider edit → its frame on the page ({len(edit_ms)} edits)",
            "value": f"median {statistics.median(edit_ms):.0f} ms, spread {Timing(edit_ms).spread('{:.0f}')} ms",
        },
        {"figure": "longest time between two frames while playing and editing", "value": f"{max(gaps_ms):.0f} ms"},
        {
            "figure": "seek back 50 s (a checkpoint, then ≤ 1 s of log)" if not ctx.quick else "seek back",
            "value": f"{seek_back * 1e3:.0f} ms",
        },
    ]
    stall = max(max(edit_ms), max(gaps_ms))
    targets = [
        {
            "figure": "no page stall over 200 ms on a slider edit (server side)",
            "target": "≤ 200 ms",
            "measured": f"{stall:.0f} ms",
            "met": "yes" if stall <= 200 else "NO",
        }
    ]
    notes = [__doc__.split("\n\n", 1)[1].replace("\n", " ").strip()]
    return [
        Table(key="log_source", title=title, columns=["figure", "value"], rows=rows, notes=notes),
        Table(
            key="log_targets",
            title="4f. Target (issue 14)",
            columns=["figure", "target", "measured", "met"],
            rows=targets,
            notes=[],
        ),
    ]
