"""``rollobs bench`` section 47 (``classroom``): a classroom's server under its room
(issue 24, docs/classroom.md).

One ``rollobs serve --classroom`` process on the paper's scenario at 1×; a presenter
and the viewers are light websocket clients (``load.WireClient``: viser's protocol,
no browser), the presenter made so by sending the token the server printed, as a
page's snippet does. Rows add viewers, then private runs (each a viewer pressing
*Try it yourself* over the wire, running at 1× beside the lecture). Per row, over a
window of wall time: the lecture's real-time factor, the slope of the simulated time on
the presenter's status line against wall time, and the longest wait for the line's next
change (a stutter on the projector); the server's CPU (the process and its children, in
cores); what the server sent each viewer. The clients run in this process, on the same
cores, so the figures include their cost of receiving."""

from __future__ import annotations

import re
import subprocess
import sys
import time

import numpy as np

from .load import WireClient, proc_cpu, wait_until
from .registry import Context, Table, section

ROWS = ((0, 0), (10, 0), (30, 0), (30, 4), (30, 8))  # (viewers, of whom with a private run)
QUICK_ROWS = ((0, 0), (3, 0), (3, 1))
GAP = "longest status gap [s]"  # the presenter's line changes every 0.2 s when all is well
SLOWEST = "slowest private run's real-time factor"
PRIVATE_GAP = "private runs' longest status gap [s]"
SENT = "sent per watching viewer [kB/s]"
SETTLE = 3.0  # [s] after a row's clients join, before its window (--quick: 1 s)


def _status(client: WireClient) -> str:
    """A client's status line (``### t = 12.34 s …``), or "" before it has one."""
    with client._lock:
        texts = [p.get("_markdown") for p in client.props.values()]
    return next((t for t in texts if isinstance(t, str) and t.startswith("### t = ")), "")


def _t(client: WireClient) -> float | None:
    """The simulated time on a client's status line, if it has one."""
    m = re.match(r"### t = ([\d.]+) s", _status(client))
    return float(m.group(1)) if m else None


def _timelines(clients: list[WireClient], window: float) -> list[list[tuple[float, float]]]:
    """Per client, (wall time, simulated time) at each change of its status line over
    ``window`` seconds: the line changes a few times a second, so a run's real-time
    factor is the slope fitted through them, not the ends' quotient."""
    seen: list[list[tuple[float, float]]] = [[] for _ in clients]
    end = time.perf_counter() + window
    while time.perf_counter() < end:
        for client, line in zip(clients, seen, strict=True):
            t = _t(client)
            if t is not None and (not line or t != line[-1][1]):
                line.append((time.perf_counter(), t))
        time.sleep(0.01)
    return seen


def _rate(line: list[tuple[float, float]]) -> tuple[float, float]:
    """The real-time factor and the longest wait between changes of one timeline."""
    wall, t = np.transpose(line)
    return float(np.polyfit(wall, t, 1)[0]), float(np.max(np.diff(wall)))


def _watching(viewer: WireClient) -> bool:
    """A viewer's page is built: its *Try it yourself* button is there (a client that
    decodes) or its page's first 100 kB arrived (one that only counts bytes)."""
    return "Try it yourself" in viewer.labels if viewer.decode else viewer.bytes > 100_000


def _token(client: WireClient, token: str) -> None:
    client.update(client.uuid_of("token"), value=token)


@section("classroom", order=47)
def classroom_rows(ctx: Context) -> Table:
    from .browser import free_port

    rows_asked = QUICK_ROWS if ctx.quick else ROWS
    window, settle = (2.0, 1.0) if ctx.quick else (15.0, SETTLE)
    port = free_port()
    server = subprocess.Popen(
        [sys.executable, "-m", "rollobs_app", "serve", "--classroom", "--run-on", "--port", str(port)],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    viewers: list[WireClient] = []
    presenter: WireClient | None = None
    rows: list[dict] = []
    try:
        url = token = None
        for line in server.stdout:
            if line.startswith("rollobs dashboard: "):
                url = line.split()[2]
            m = re.search(r"\?token=(\S+)", line)
            if m:
                token = m.group(1)
                break
        presenter = WireClient(url).start()
        assert wait_until(lambda: "token" in presenter.labels, 60.0), "no page for the presenter"
        _token(presenter, token)
        # (the run starts on NumPy while numba compiles, the first time: minutes)
        compiled = lambda: "Speed = 1×" in presenter.labels and "· compiled engine" in _status(presenter)  # noqa: E731
        assert wait_until(compiled, 900.0), "the lecture never ran on the compiled engine"
        private, forks = 0, max(n for _, n in rows_asked)
        for n_viewers, n_private in rows_asked:
            while len(viewers) < n_viewers:
                viewers.append(WireClient(url, decode=len(viewers) < forks).start())
            assert wait_until(lambda w=viewers[private:]: all(_watching(v) for v in w), 120.0), "viewers' pages"
            while private < n_private:
                viewers[private].click(viewers[private].uuid_of("Try it yourself"))
                private += 1
            assert wait_until(lambda f=viewers[:private]: all("Back to the lecture" in v.labels for v in f), 120.0)
            time.sleep(settle)
            watching = viewers[private:]
            bytes0 = sum(v.bytes for v in watching)
            c0, w0 = proc_cpu(server.pid, children=True), time.perf_counter()
            lecture, *forked = (_rate(line) for line in _timelines([presenter, *viewers[:private]], window))
            c1, w1 = proc_cpu(server.pid, children=True), time.perf_counter()
            bytes1 = sum(v.bytes for v in watching)
            row = {
                "viewers": n_viewers,
                "private runs": n_private,
                "lecture real-time factor": lecture[0],
                GAP: lecture[1],
                SLOWEST: min((r for r, _ in forked), default=None),
                PRIVATE_GAP: max((g for _, g in forked), default=None),
                "server CPU [cores]": (c1 - c0) / (w1 - w0),
                SENT: (bytes1 - bytes0) / len(watching) / (w1 - w0) / 1e3 if watching else 0.0,
            }
            ctx.log(
                f"  classroom, {n_viewers} viewers, {n_private} private: lecture at "
                f"{row['lecture real-time factor']:.3f}×, server {row['server CPU [cores]']:.2f} cores"
            )
            rows.append(row)
    finally:
        for v in viewers:
            v.close()
        if presenter is not None:
            presenter.close()
        server.terminate()
        server.wait(30)
    return Table(
        key="classroom",
        title="Classroom (issue 24)",
        columns=[
            "viewers",
            "private runs",
            "lecture real-time factor",
            GAP,
            SLOWEST,
            PRIVATE_GAP,
            "server CPU [cores]",
            SENT,
        ],
        rows=rows,
        notes=[
            f"`rollobs serve --classroom --run-on` on the paper's scenario at 1×; {window:g} s windows of wall "
            f"time after {settle:g} s of settling; the presenter and viewers are light websocket clients in the "
            "bench's process (viser's protocol; those that fork decode their frames, the others count bytes), on "
            "the same 2 cores as the server. Each private "
            "run is a fork of the lecture at 1× with its own page. Target: the lecture at ≥ 0.99× with 30 "
            "viewers and the cap of private runs (8).",
        ],
    )
