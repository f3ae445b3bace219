"""``rollobs serve``, and ``rollobs replay`` without options: the dashboard until Ctrl-C. viser is
imported only when one of them runs (so ``rollobs run`` stays fast)."""

from __future__ import annotations

import sys
import time
from pathlib import Path

from ..errors import UserError
from ..scenario import command_line_scenario
from .common import SCENARIO_HELP, add_model, note, sigterm_as_interrupt

LOOPBACK = ("127.0.0.1", "localhost", "::1")
MAX_PRIVATE = 8  # (dashboard.classroom.MAX_PRIVATE: viser is imported only when the dashboard runs)
COMPILE_NOTE_EVERY = 10.0  # [s] between the terminal's lines on a compilation in progress


def add_parser(sub) -> None:
    s = sub.add_parser(
        "serve",
        help="serve the live dashboard (viser) and print its URL to open in a browser",
        description="Serve the live dashboard and print its URL; open it in a browser. The run "
        "starts when the first browser opens the page (unless --paused or --lecture); "
        "every tab shares it. Ctrl-C stops the server.",
    )
    s.add_argument(
        "scenario",
        nargs="?",
        help=f"{SCENARIO_HELP} (default: paper_mu_split; with --model, the model's default scenario)",
    )
    add_net(s)
    add_model(s, "the dashboard")
    s.add_argument(
        "--paused",
        action="store_true",
        help="start paused, until Run is pressed on the page (else the run starts when the first "
        "browser opens the page)",
    )
    s.add_argument(
        "--lecture",
        action="store_true",
        help="lecture mode: paused at t = 0, the Help's experiments as one-click steps (a Lecture tab), "
        "larger text and shorter plots for a projector",
    )
    s.add_argument(
        "--run-on",
        action="store_true",
        help="the live run goes on past the scenario's end with its last inputs (else it stops there "
        "and says so, until Run is pressed)",
    )
    s.add_argument("--record", metavar="DIR", help="record the live run from the start into DIR (created if missing)")
    s.add_argument(
        "--log",
        metavar="LOG.csv",
        help="run the observer on a measurement log instead of the simulated plant (docs/logs.md); "
        "the scenario gives the vehicle and the gains",
    )
    s.add_argument(
        "--viewers-can-control",
        action="store_true",
        help="with --host: every page controls the run, as on the loopback (a lab where that is wanted); "
        "else pages are viewers and only the presenter's URL, with its token, controls it (docs/classroom.md)",
    )
    s.add_argument(
        "--classroom",
        action="store_true",
        help="presenter and viewers on the loopback too (to try a classroom on one machine); "
        "it is on with --host unless --viewers-can-control",
    )
    s.add_argument(
        "--max-private",
        type=int,
        default=MAX_PRIVATE,
        metavar="N",
        help=f"in a classroom: at most N viewers' private runs at once (default {MAX_PRIVATE}, for 2 cores)",
    )
    s.add_argument(
        "--scenario",
        dest="scenario_opt",
        metavar="SCENARIO",
        help="the scenario to serve, given as an option instead of the positional SCENARIO (a bundled "
        "name or a TOML file)",
    )
    s.set_defaults(func=cmd_serve)


def add_net(p) -> None:
    """--host, --port (``serve``, and ``replay`` in the dashboard)."""
    p.add_argument(
        "--host",
        default="127.0.0.1",
        help="interface to bind (default 127.0.0.1; anything else is reachable from the network)",
    )
    p.add_argument(
        "--port",
        type=int,
        default=8080,
        help="TCP port to serve on (default 8080; if it is busy, the next free one, as the URL shows)",
    )


def cmd_serve(args) -> int:
    if args.scenario_opt is not None:
        if args.scenario not in (None, args.scenario_opt):
            raise UserError(f"serve: two scenarios, {args.scenario} and --scenario {args.scenario_opt}")
        args.scenario = args.scenario_opt
    if args.scenario is None and args.model is None:
        args.scenario = "paper_mu_split"
    # a bad scenario is a one-line error before any server starts
    scenario = command_line_scenario(args.scenario, args.model)
    if args.record is not None:
        if args.log is not None:
            raise UserError("serve: --record records the simulated plant; on a log, `rollobs estimate LOG --rrd FILE`")
        try:
            Path(args.record).mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise UserError(f"--record {args.record}: cannot create the directory: {e.strerror}") from None
    if args.max_private < 0:
        raise UserError(f"--max-private {args.max_private}: not a number of runs (0 or more)")
    if args.classroom and args.viewers_can_control:
        raise UserError("serve: --classroom and --viewers-can-control ask for opposite things; choose one")
    return serve(
        scenario,
        name=Path(args.scenario).stem if args.scenario else None,
        classroom=args.classroom or (args.host not in LOOPBACK and not args.viewers_can_control),
        max_private=args.max_private,
        host=args.host,
        port=args.port,
        running=not args.paused,
        record=args.record,
        lecture=args.lecture,
        log=args.log,
        stop_at_end=not args.run_on,
    )


def reachable(url: str, host: str) -> str:
    """``url`` with this machine's address on the network in place of a wildcard bind
    (0.0.0.0, ::), which no browser can open."""
    if host not in ("0.0.0.0", "::", ""):
        return url
    import socket

    try:  # the interface a packet to the outside would leave by (nothing is sent)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.connect(("10.255.255.255", 1))
            address = s.getsockname()[0]
    except OSError:
        address = socket.gethostname()
    return url.replace(f"//{host}:", f"//{address}:", 1)


def say_compiling(live, said: dict[bool, float], say=note) -> None:
    """The terminal's lines on the compiled engine's first compilation (``live.warming``):
    when it starts, every ``COMPILE_NOTE_EVERY`` s with the time so far and the time
    expected, and when the compiled engine is ready. ``said``: warm-up (``batch``) → the time of the
    last line (the caller keeps it between calls; ``inf`` once the end was said)."""
    now = live.clock()
    for batch, state in list(live.warming.items()):
        last = said.get(batch)
        if not state.compiling or last == float("inf"):
            continue
        if state.ended is not None:
            if state.failed is None:
                say(f"the compiled engine is ready after {state.ended - state.started:.0f} s; the run goes on with it")
            said[batch] = float("inf")
        elif last is None:
            say(
                f"compiling the compiled engine (first start only, about {state.expected:.0f} s); "
                "the page runs on the NumPy engine meanwhile"
            )
            said[batch] = now
        elif now - last >= COMPILE_NOTE_EVERY:
            say(f"compiling the compiled engine: {now - state.started:.0f} s of about {state.expected:.0f} s")
            said[batch] = now


def play(args) -> int:
    """``rollobs replay FILE.rrd``: the recording in the dashboard's playback."""
    path = Path(args.file)
    if not path.is_file():
        raise UserError(f"{path}: no such file")
    return serve(None, host=args.host, port=args.port, replay=str(path))


def serve(
    scenario=None,
    name: str | None = None,
    host: str = "127.0.0.1",
    port: int = 8080,
    replay: str | None = None,
    running: bool = True,
    record: str | None = None,
    lecture: bool = False,
    log: str | None = None,
    stop_at_end: bool = False,
    classroom: bool = False,
    max_private: int = MAX_PRIVATE,
    out=sys.stdout,
) -> int:
    """Run the dashboard until Ctrl-C (the ``rollobs serve``/``replay`` command);
    ``running``: from the first browser's connection on; ``record``: a directory,
    recording on from the start (files written there); ``lecture``: lecture mode.
    ``scenario``: a ``Scenario``, a bundled name or a file (None: ``paper_mu_split``, or
    the recording's to ``replay``); ``name``: what the page calls it; ``classroom``:
    pages are viewers, but the presenter's (docs/classroom.md)."""
    from ..dashboard.app import Dashboard

    if host not in LOOPBACK:
        reach = (
            "watch the run (only the presenter's URL controls it; plain HTTP, docs/classroom.md)"
            if classroom
            else "control the simulation and read its files"
        )
        print(f"rollobs: warning: serving on {host}: anyone who can reach this address can {reach}", file=sys.stderr)

    # `kill` stops as cleanly as Ctrl-C, from before the port is taken (a SIGTERM just
    # after the server starts listening must not kill the process unfinalised)
    with sigterm_as_interrupt():
        dash = Dashboard(
            scenario,
            name=name,
            host=host,
            port=port,
            replay=replay,
            running=running,
            record_dir=record,
            start_on_browser=True,
            lecture=lecture,
            log=log,
            stop_at_end=stop_at_end,
            classroom=classroom,
            max_private=max_private,
        )
        try:
            if record is not None:
                dash.live.record(True)  # queued before the first step: the file starts at t = 0
            dash.start()
            if record is not None:
                print(f"rollobs: recording to {record}", file=out, flush=True)
            for line in dash.live.log.notes if dash.live.log is not None else ():
                print(f"rollobs: warning: {line}", file=sys.stderr, flush=True)
            pb = dash.page.playback if dash.page is not None else None
            if pb is not None and pb.traj.status == "truncated":
                print(f"rollobs: warning: {replay}: {pb.traj.message}", file=sys.stderr, flush=True)
            waits = "; the run starts when a browser opens it" if running and replay is None and not lecture else ""
            url = reachable(dash.url, host)
            print(f"rollobs dashboard: {url}  (Ctrl-C to stop{waits})", file=out, flush=True)
            if classroom:
                print(
                    f"rollobs classroom: pages opened at {url} are viewers; the presenter's page, which "
                    f"controls the run (keep it to yourself): {reachable(dash.presenter_url, host)}",
                    file=out,
                    flush=True,
                )
            # short sleeps: the kernel may hand SIGINT/SIGTERM to another thread, and Python
            # runs the handler only when the main thread next executes bytecode
            said: dict[bool, float] = {}
            while True:
                time.sleep(0.2)
                say_compiling(dash.live, said)
        except KeyboardInterrupt:
            print("rollobs: stopping…", file=out, flush=True)
        finally:
            dash.stop()
        return 0
