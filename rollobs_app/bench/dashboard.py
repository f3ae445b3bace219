"""``rollobs bench`` section 4: the dashboard measured in real headless Chromium.

* Real-time factor: the paper's scenario at default settings with recording on,
  streaming to 1 and to 3 browser pages (separate contexts of one Chromium), asked
  for 1× (does it keep real time?) and for 10× (how far it could go: the headroom).
  Simulated over wall time in consecutive windows read from the published snapshots;
  each row gives the median and the spread over the windows, the plot frames each
  browser received per second (counted in the browser, at uPlot's ``setData``), and
  the CPU the server process and the browsers used.
* Latency: a θ1 slider step sent by a key press in the browser (ArrowRight/Left on
  the slider), until the browser's θ̂-against-θ plot holds the new θ1 as its newest
  point; both instants taken in the browser (``performance.now()``). Median and
  spread over several changes, at random phases of the frame clock.

The browsers run on the same cores as the server (2 on the reference machine), so the
figures include their cost. ``ctx.quick``: one browser, short windows, two changes.
"""

from __future__ import annotations

import os
import random
import statistics
import tempfile
import time
from pathlib import Path

from ..dashboard.guard import uuid_of
from ..scenario.schema import Numerics
from .load import descendants, proc_cpu
from .registry import Table, Timing, section

# JS: count the frames a plot receives and time the first frame whose θ1 series ends
# at the target value after the key press that sent it. Idempotent: it wraps the
# chart again if viser rebuilt it (called before every read).
_HOOK = """(id) => {
  const L = window.__rollobsBench ??= {frames: 0, target: null, sent: null, seen: []};
  const c = window.__viserTestpoints.uplots[id].chart;
  if (c.__rollobs) return;
  c.__rollobs = true;
  const setData = c.setData.bind(c);
  c.setData = (d, reset) => {
    L.frames++;
    if (L.target !== null && L.sent !== null) {
      const a = d[1];
      if (Math.abs(a[a.length - 1] - L.target) < 1e-9) { L.seen.push(performance.now() - L.sent); L.target = null; }
    }
    return setData(d, reset);
  };
}"""
_ARM = """([target, id]) => {
  const L = window.__rollobsBench; L.target = target; L.sent = null;
  const thumb = document.querySelector(`[id="${id}"] [role="slider"]`);
  thumb.addEventListener("keydown", () => { L.sent = performance.now(); }, {capture: true, once: true});
}"""


def _cpu_seconds(pids) -> float:
    return sum(proc_cpu(pid) for pid in pids)


def _spread(xs: list[float], fmt: str = "{:.3g}") -> str:
    return Timing(list(xs)).spread(fmt)


class _Session:
    """One dashboard (paper scenario, recording on) and ``clients`` browser pages."""

    def __init__(self, browser, clients: int, record_dir: Path) -> None:
        from ..dashboard.app import Dashboard
        from .browser import free_port, open_page

        self.dash = Dashboard("paper_mu_split", port=free_port(), record_dir=record_dir).start()
        self.pages = []
        try:
            for _ in range(clients):
                self.pages.append(open_page(browser, self.dash))
            self.dash.live.record(True)
            self._wait(lambda: self.dash.live.latest.recording is not None, 10.0)
            for _, page in self.pages:
                page.evaluate(_HOOK, uuid_of(self.dash.p_theta))
        except BaseException:
            self.close()
            raise

    def _wait(self, pred, timeout: float) -> bool:
        page = self.pages[0][1]
        t0 = time.perf_counter()
        while time.perf_counter() - t0 < timeout:
            if pred():
                return True
            page.wait_for_timeout(20)
        return False

    def close(self) -> None:
        for ctx, _ in self.pages:
            ctx.close()
        self.dash.stop()

    def _read(self, page, what: str):
        page.evaluate(_HOOK, uuid_of(self.dash.p_theta))
        return page.evaluate(f"() => window.__rollobsBench.{what}")

    def frames(self) -> list[int]:
        return [self._read(page, "frames") for _, page in self.pages]

    def rtf_windows(self, speed: float, windows: int, seconds: float) -> dict:
        """Simulated over wall time in ``windows`` consecutive windows of ``seconds``."""
        live, page = self.dash.live, self.pages[0][1]
        live.set_speed(speed)
        page.wait_for_timeout(1500)  # settle at the new pace
        kids = descendants(os.getpid())  # the playwright driver and Chromium
        rtf, fps = [], []
        c_srv, c_br, w0 = time.process_time(), _cpu_seconds(kids), time.perf_counter()
        for _ in range(windows):
            f0, s0, t0 = self.frames(), live.latest.t, time.perf_counter()
            page.wait_for_timeout(seconds * 1000)
            f1, s1, t1 = self.frames(), live.latest.t, time.perf_counter()
            if live.latest.status != "running":
                raise RuntimeError(f"the run stopped: {live.latest.status} {live.latest.message}")
            rtf.append((s1 - s0) / (t1 - t0))
            fps.append(min(b - a for a, b in zip(f0, f1)) / (t1 - t0))
        wall = time.perf_counter() - w0
        return dict(
            rtf=rtf,
            fps=fps,
            cpu_server=(time.process_time() - c_srv) / wall,
            cpu_browsers=(_cpu_seconds(kids) - c_br) / wall,
        )

    def map_while_live(self, points: int, horizon: float, seconds: float) -> dict:
        """A ``points`` × ``points`` tuning map (Γ × ψ, the θ̂ convergence time) of the
        run to ``horizon``, computed from the Map tab while the live run goes on at 1×:
        the map's wall time and the live real-time factor in windows of ``seconds``."""
        live, page, mt = self.dash.live, self.pages[0][1], self.dash.map_tab
        for name in ("Horizontal", "Vertical"):
            mt.axes[name][4].value = points
        mt.horizon.value = horizon
        live.set_speed(1.0)
        page.wait_for_timeout(1500)
        rtf, t0 = [], time.perf_counter()
        mt.start()
        while mt.busy:
            s0, w0 = live.latest.t, time.perf_counter()
            page.wait_for_timeout(seconds * 1000)
            if mt.busy:  # a whole window of the map
                rtf.append((live.latest.t - s0) / (time.perf_counter() - w0))
        wall = time.perf_counter() - t0
        if mt.map is None or mt.map.values.size != points * points:
            raise RuntimeError(f"the map did not compute: {mt.status_md.content}")
        return dict(wall=wall, rtf=rtf, engine=live.latest.engine)

    def latency(self, changes: int) -> list[float]:
        """Milliseconds from a θ1 key press in the first page to the new θ1 in that
        page's plot data, for ``changes`` alternating steps of the slider."""
        dash, page = self.dash, self.pages[0][1]
        uuid = uuid_of(dash.theta[0])
        thumb = page.locator(f'[id="{uuid}"] [role="slider"]')
        page.get_by_role("tab", name="Tune").first.click()
        thumb.wait_for()
        out = []
        rng = random.Random(1)
        for k in range(changes):
            now = float(thumb.get_attribute("aria-valuenow"))
            key, target = ("ArrowRight", round(now + 0.01, 2)) if k % 2 == 0 else ("ArrowLeft", round(now - 0.01, 2))
            self._read(page, "frames")  # hooked
            page.evaluate(_ARM, [target, uuid])
            seen = len(self._read(page, "seen"))
            thumb.press(key)
            if not self._wait(lambda seen=seen: len(self._read(page, "seen")) > seen, 10.0):
                raise RuntimeError(f"θ1 = {target} did not reach the browser's plot within 10 s")
            out.append(self._read(page, "seen")[-1])
            page.wait_for_timeout(250 + rng.uniform(0, 250))  # the next change at another frame phase
        if abs(dash.live.latest.value("theta_1") - target) > 1e-9:
            raise RuntimeError("the simulation does not hold the θ1 the browser sent")
        return out


def _map_alone(engine: str, points: int, horizon: float) -> float:
    """Wall time of the Map tab's default map (``map_while_live``) with no live run and
    no browser: the same grid, figure of merit and worker processes."""
    from ..dashboard.tuning import DEFAULT_X, DEFAULT_Y, executor
    from ..scenario import load, resolve
    from ..sweep.maps import axis, compute_map, default_range

    base = load(resolve("paper_mu_split")).edits({"run.duration": horizon, "numerics.engine": engine})

    def axis_of(key: str):
        lo, hi, log = default_range(base, key)
        return axis(base, key, lo, hi, points, log)

    x, y = axis_of(DEFAULT_X), axis_of(DEFAULT_Y)
    t0 = time.perf_counter()
    compute_map(base, x, y, "t_conv", executor=executor())
    return time.perf_counter() - t0


@section("dashboard", order=40)
def dashboard_rows(ctx) -> Table | list[Table]:
    from .browser import launch, unavailable

    reason = unavailable()
    if reason:
        return Table(
            key="dashboard",
            title="4. Dashboard (headless Chromium)",
            columns=["figure"],
            rows=[],
            notes=[f"not measured: {reason}"],
        )
    from playwright.sync_api import sync_playwright

    quick = ctx.quick
    client_counts = (1,) if quick else (1, 3)
    speeds = (1.0,) if quick else (1.0, 10.0)
    windows, seconds = (2, 1.0) if quick else (4, 5.0)
    changes = 2 if quick else 15
    rows, lat_rows, map_rows = [], [], []
    points, horizon = (4, 2.0) if quick else (12, 10.0)
    for engine in ("auto",) if quick else ("auto", "numpy"):
        wall = _map_alone(engine, points, horizon)
        ctx.log(f"  {points} × {points} tuning map of {horizon:g} s runs, {engine} engine, alone: {wall:.1f} s")
        map_rows.append(
            {
                "map": f"{points} × {points}, runs of {horizon:g} s",
                "beside": "nothing",
                "engine": "numba" if engine == "auto" else engine,
                "wall [s]": wall,
                "live real-time factor (median)": None,
                "spread": "—",
                "windows": 0,
                "rtf": [],
            }
        )
    load = [os.getloadavg()[0]]
    ctx.log("dashboard in headless Chromium")
    with tempfile.TemporaryDirectory(prefix="rollobs-bench-dash-") as tmp, sync_playwright() as p:
        browser = launch(p)
        try:
            for n in client_counts:
                s = _Session(browser, n, Path(tmp) / f"rec{n}")
                try:
                    for speed in speeds:
                        m = s.rtf_windows(speed, windows, seconds)
                        ctx.log(
                            f"  {n} browser(s), asked {speed:g}×: real-time factor {statistics.median(m['rtf']):.3g}"
                        )
                        rows.append(
                            {
                                "browsers": n,
                                "asked": f"{speed:g}×",
                                "real-time factor": statistics.median(m["rtf"]),
                                "spread": _spread(m["rtf"]),
                                "windows": len(m["rtf"]),
                                "plot frames/s (slowest browser)": statistics.median(m["fps"]),
                                "server CPU [cores]": m["cpu_server"],
                                "browsers CPU [cores]": m["cpu_browsers"],
                                "rtf": m["rtf"],
                                "fps": m["fps"],
                            }
                        )
                    if n == 1:
                        mp = s.map_while_live(points, horizon, 2.0)
                        ctx.log(
                            f"  {points} × {points} tuning map of {horizon:g} s runs: {mp['wall']:.1f} s, "
                            f"live real-time factor meanwhile {statistics.median(mp['rtf'] or [0]):.3g}"
                        )
                        map_rows.append(
                            {
                                "map": f"{points} × {points}, runs of {horizon:g} s",
                                "beside": "the live run at 1×, 1 browser",
                                "engine": mp["engine"],
                                "wall [s]": mp["wall"],
                                "live real-time factor (median)": statistics.median(mp["rtf"]) if mp["rtf"] else None,
                                "spread": _spread(mp["rtf"]) if mp["rtf"] else "—",
                                "windows": len(mp["rtf"]),
                                "rtf": mp["rtf"],
                            }
                        )
                    s.dash.live.set_speed(1.0)
                    lat = s.latency(changes)
                    ctx.log(f"  {n} browser(s): slider → plot latency median {statistics.median(lat):.0f} ms")
                    q = statistics.quantiles(lat, n=10)[-1] if len(lat) >= 2 else lat[0]
                    lat_rows.append(
                        {
                            "browsers": n,
                            "changes": len(lat),
                            "median [ms]": statistics.median(lat),
                            "spread [ms]": _spread(lat, "{:.0f}"),
                            "p90 [ms]": q,
                            "ms": lat,
                        }
                    )
                    recorded = s.dash.live.latest.recording
                    if recorded is None or not Path(recorded).exists():
                        raise RuntimeError("the recording did not run during the measurement")
                finally:
                    s.close()
                load.append(os.getloadavg()[0])
        finally:
            browser.close()
    cores = os.cpu_count()
    notes = [
        f"The paper's scenario at default settings (characteristics, Δt = {Numerics().dt * 1e3:g} ms), "
        f"recording to .rrd on, every plot streaming at 25 frames/s; real-time factor = simulated s / wall s "
        f"over {windows} consecutive windows of {seconds:g} s (median, spread min–max). "
        "Asked 10×: as fast as the machine goes with the browsers open.",
        f"The browsers are headless Chromium pages (software WebGL) on the same {cores} cores as the server: their "
        "rendering competes with the simulation, and the CPU columns (cores busy: 1.0 = one core) show how much. "
        f"Load average during the section: {', '.join(f'{x:.1f}' for x in load)} (other work on the machine counts).",
        "Plot frames/s: uPlot setData calls counted in the browser receiving the fewest.",
    ]
    lat_notes = [
        "A θ1 slider step (±0.01) sent by a key press in the browser, to the first frame whose θ-against-θ̂ plot data "
        "ends at the new θ1, both instants in the browser (performance.now()); alternating steps 250–500 ms apart "
        "(random phase against the 25 Hz UI frames and 30 Hz snapshots). Recording on, asked 1×.",
    ]
    targets = []
    for r in rows:
        if r["asked"] == "1×":
            x = r["real-time factor"]
            targets.append(
                {
                    "figure": f"real-time factor, recording on, {r['browsers']} browser(s)",
                    "target": "≥ 1×",
                    "measured": f"{x:.3g} (spread {r['spread']})",
                    "met": "yes" if x >= 0.99 else "NO",
                }
            )
    for r in lat_rows:
        x = r["median [ms]"]
        targets.append(
            {
                "figure": f"slider → plot latency, {r['browsers']} browser(s)",
                "target": "≤ 200 ms",
                "measured": f"median {x:.0f} ms (spread {r['spread [ms]']}, p90 {r['p90 [ms]']:.0f})",
                "met": "yes" if x <= 200 else "NO",
            }
        )
    for r in map_rows:
        if r["map"].startswith("12 × 12") and r["engine"] == "numba":
            x, live = r["wall [s]"], r["live real-time factor (median)"]
            targets.append(
                {
                    "figure": f"tuning map {r['map']} ({r['engine']}), beside {r['beside']}",
                    "target": "≤ 20 s",
                    "measured": f"{x:.1f} s",
                    "met": "yes" if x <= 20 else "NO",
                }
            )
            if r["windows"]:
                targets.append(
                    {
                        "figure": "live run while the map computes, 1 browser",
                        "target": "≥ 0.99×",
                        "measured": f"{live:.3g} (spread {r['spread']})",
                        "met": "yes" if live >= 0.99 else "NO",
                    }
                )
    map_notes = [
        "The Map tab's default keys (Γ × ψ, a decade either side of the paper's values, log spacing) and "
        "figure of merit (θ̂ convergence time after the last friction change), in its worker processes "
        "(spawned, nice +10, one per core less one); wall includes their start. Beside nothing: no live run, "
        "no browser. Beside the live run: started from the Map tab while the live run streams to one "
        "browser at 1× with recording on (the browser's software WebGL takes about 1.4 of the 2 cores, "
        "table 4), wall = start to the map on the page; the live real-time factor is read in whole 2 s "
        "windows while the map computes."
    ]
    target_notes = [
        "Real time counts as kept at ≥ 0.99: the pacing holds the run at the asked speed, and a window "
        "read from 30 Hz snapshots is exact to about 1 %."
    ]
    return [
        Table(
            key="dashboard",
            title="4. Dashboard in headless Chromium: real-time factor with recording on",
            columns=[
                "browsers",
                "asked",
                "real-time factor",
                "spread",
                "windows",
                "plot frames/s (slowest browser)",
                "server CPU [cores]",
                "browsers CPU [cores]",
            ],
            rows=rows,
            notes=notes,
        ),
        Table(
            key="dashboard_latency",
            title="4b. Dashboard: slider change to the browser's plot data",
            columns=["browsers", "changes", "median [ms]", "spread [ms]", "p90 [ms]"],
            rows=lat_rows,
            notes=lat_notes,
        ),
        Table(
            key="dashboard_map",
            title="4c. Dashboard: a tuning map while the live run goes on",
            columns=["map", "beside", "engine", "wall [s]", "live real-time factor (median)", "spread", "windows"],
            rows=map_rows,
            notes=map_notes,
        ),
        Table(
            key="dashboard_targets",
            title="4d. Targets (issues 4 and 12)",
            columns=["figure", "target", "measured", "met"],
            rows=targets,
            notes=target_notes,
        ),
    ]
