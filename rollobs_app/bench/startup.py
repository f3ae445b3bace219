"""``rollobs bench`` section 85 (``startup``): the compiled engine's first compilation
and the start-up a user waits for (issue 21, D): ``rollobs run`` on an empty numba
cache, the batch kernel after it, the warm ``rollobs run … --export``, and the first
``rollobs serve`` on an empty cache, from the page opening in a browser to the
compiled engine taking over (idle, and beside one busy process)."""

from __future__ import annotations

import os
import queue
import re
import subprocess
import sys
import tempfile
import threading
import time

from .registry import Context, Table, section
from .targets import _env, cli_run_wall

ANNOUNCED = "compiling (first run only)…"
SERVE_TIMEOUT = 900.0  # [s] the longest the serve rows wait for the compiled engine


def _load() -> float:
    return os.getloadavg()[0]


def _timed_process(cmd: list[str], env: dict) -> tuple[float, float, str]:
    """Run ``cmd``: (wall, CPU of the process, its stderr)."""
    import resource

    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    r = subprocess.run(cmd, check=True, capture_output=True, text=True, env=env)
    wall = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime), r.stderr


def cold(ctx: Context) -> dict:
    """In an empty numba cache: ``rollobs run paper_mu_split`` (what it needs compiled),
    then the batch kernel in a new process (``warm_engine(batch=True)``, as a first sweep
    or a run with observer variants compiles it). Wall and CPU of each, the load average
    before each, and whether the run said it compiles."""
    with tempfile.TemporaryDirectory() as d:
        env = _env({"NUMBA_CACHE_DIR": d})
        load_run = _load()
        run = _timed_process([sys.executable, "-m", "rollobs_app", "run", str(ctx.paper_scenario), "--quiet"], env)
        load_batch = _load()
        batch = _timed_process(
            [sys.executable, "-c", "from rollobs_app.scenario import warm_engine; warm_engine(batch=True)"], env
        )
    ctx.log(f"  cold compile: run {run[0]:.1f} s ({run[1]:.1f} s CPU), batch kernel {batch[0]:.1f} s")
    return dict(
        run_wall=run[0],
        run_cpu=run[1],
        announced=ANNOUNCED in run[2],
        run_load=load_run,
        batch_wall=batch[0],
        batch_cpu=batch[1],
        batch_load=load_batch,
    )


def _reader(stream, name: str, lines: queue.Queue) -> None:
    for line in stream:
        lines.put((time.perf_counter(), name, line.rstrip("\n")))


def serve_takeover(ctx: Context, busy: bool) -> dict:
    """The first ``rollobs serve`` on an empty numba cache, one headless Chromium page
    opened as soon as it prints its URL: the seconds from the page's controls showing
    to its status line naming the compiled engine; whether the page and the terminal
    said it compiles (with the time so far); the simulated time the page's run made on
    NumPy meanwhile. ``busy``: one other process spins a core all along."""
    from playwright.sync_api import sync_playwright

    from .browser import VIEWPORT, free_port, launch

    port = free_port()
    with tempfile.TemporaryDirectory() as d:
        env = _env({"NUMBA_CACHE_DIR": d})
        spinner = subprocess.Popen([sys.executable, "-c", "while True: pass"]) if busy else None
        load = _load()
        server = subprocess.Popen(
            [sys.executable, "-m", "rollobs_app", "serve", "--port", str(port)],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        lines: queue.Queue = queue.Queue()
        for stream, name in ((server.stdout, "out"), (server.stderr, "err")):
            threading.Thread(target=_reader, args=(stream, name, lines), daemon=True).start()
        seen: list[tuple[float, str, str]] = []
        try:
            url = None
            while url is None:
                seen.append(lines.get(timeout=120))
                m = re.search(r"rollobs dashboard: (\S+)", seen[-1][2])
                url = m.group(1) if m else None
            with sync_playwright() as p:
                browser = launch(p)
                page = browser.new_page(viewport={"width": VIEWPORT[0], "height": VIEWPORT[1]})
                page.goto(url)
                page.get_by_role("tab", name="Run").first.wait_for(timeout=120_000)
                t_open = time.perf_counter()
                text = lambda: page.evaluate("document.body.innerText")  # noqa: E731
                page.wait_for_function(
                    "document.body.innerText.includes('compiling the compiled engine') || "
                    "document.body.innerText.includes('· compiled engine')",
                    timeout=120_000,
                )
                first = text()
                page.wait_for_function(
                    "document.body.innerText.includes('· compiled engine')", timeout=SERVE_TIMEOUT * 1000, polling=200
                )
                t_switch = time.perf_counter()
                last = text()
                browser.close()
        finally:
            server.terminate()
            server.wait(30)
            if spinner is not None:
                spinner.kill()
                spinner.wait()
        while not lines.empty():
            seen.append(lines.get())
    times = [float(x) for x in re.findall(r"t = ([\d.]+) s", first)[:1] + re.findall(r"t = ([\d.]+) s", last)[:1]]
    said = [line for _, name, line in seen if name == "err" and "compiling the compiled engine" in line]
    out = dict(
        seconds=t_switch - t_open,
        page_said=bool(re.search(r"compiling the compiled engine \(first start only\): \d+ s of about", first)),
        terminal_said=bool(said) and "first start only" in said[0],
        simulated=times[1] - times[0] if len(times) == 2 else float("nan"),
        load=load,
        busy=busy,
    )
    beside = " beside a busy process" if busy else ""
    ctx.log(f"  first serve{beside}: the compiled engine {out['seconds']:.1f} s after the page opened")
    return out


def _row(figure: str, target: str, wall: float, cpu: float | str, load: float, met: str) -> dict:
    return {"figure": figure, "target": target, "wall [s]": wall, "CPU [s]": cpu, "load": load, "met": met}


@section("startup", order=85)
def startup(ctx: Context) -> Table:
    rows: list[dict] = []
    if not ctx.quick:
        c = cold(ctx)
        rows.append(
            _row(
                figure="first compilation of what `rollobs run` needs (`rollobs run paper_mu_split`, cold cache)",
                target="≤ 30 s, announced",
                wall=c["run_wall"],
                cpu=c["run_cpu"],
                load=c["run_load"],
                met="yes" if c["run_wall"] <= 30.0 and c["announced"] else "NO",
            )
            | {"announced": c["announced"]}
        )
        rows.append(
            _row(
                figure="the batch kernel after it (a new process, `warm_engine(batch=True)`)",
                target="≤ 15 s more",
                wall=c["batch_wall"],
                cpu=c["batch_cpu"],
                load=c["batch_load"],
                met="yes" if c["batch_wall"] <= 15.0 else "NO",
            )
        )
        tm = cli_run_wall(ctx)
        rows.append(
            _row(
                figure="`rollobs run scenarios/paper_mu_split.toml --export out.csv`, warm cache, median of 3",
                target="≤ 1 s",
                wall=tm.median,
                cpu=tm.cpu_median,
                load=_load(),
                met="yes" if tm.median <= 1.0 else "NO",
            )
        )
    from .browser import unavailable

    why = unavailable()
    for busy in (False, True):
        label = "first `rollobs serve`, cold cache: page open → compiled engine" + (
            ", one other busy process" if busy else ", otherwise idle"
        )
        if ctx.quick or why:
            continue
        s = serve_takeover(ctx, busy)
        said = s["page_said"] and s["terminal_said"]
        rows.append(
            _row(
                figure=label,
                target="≤ 45 s, said on the page and the terminal" if not busy else "said on the page and the terminal",
                wall=s["seconds"],
                cpu="—",  # the server's and the browser's: not this process's
                load=s["load"],
                met=("yes" if said and (busy or s["seconds"] <= 45.0) else "NO")
                + f" (page {'said' if s['page_said'] else 'silent'}, "
                f"terminal {'said' if s['terminal_said'] else 'silent'}; "
                f"the page's run made {s['simulated']:.3g} s on NumPy meanwhile)",
            )
        )
    notes = [
        "--quick skips these (each compiles from an empty cache)"
        if ctx.quick
        else "Each cold figure runs in new processes with NUMBA_CACHE_DIR set to an empty folder; CPU counts "
        "the process (and its children), less disturbed than wall by other work on the shared cores; load is "
        "the 1-minute load average just before. The serve rows open one headless Chromium page (software "
        "WebGL, which takes about a core itself) as soon as the server prints its URL; the busy process spins "
        "one core in Python all along.",
    ]
    if why and not ctx.quick:
        notes.append(f"The serve rows were not run: {why}.")
    return Table(
        key="startup",
        title="Compile and start-up (issue 21)",
        columns=["figure", "target", "wall [s]", "CPU [s]", "load", "met"],
        rows=rows,
        notes=notes,
    )
