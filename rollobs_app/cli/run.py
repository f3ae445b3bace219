"""``rollobs run``, ``scenarios``, ``replay`` (its export and summary) and ``figures``."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from ..errors import UserError
from ..io.export import check_export_path, export
from ..scenario import bundled, check_events, command_line_scenario, describe, load_model, simulate_scenario
from .common import SCENARIO_HELP, add_model, add_tol, note, progress_bar, sigterm_as_interrupt


def cmd_run(args) -> int:
    given = (args.scenario is not None) + (args.from_rrd is not None)
    if given > 1 or (given == 0 and args.model is None):  # --model alone: its model's default scenario
        raise UserError("run: give a scenario or --from FILE.rrd, one of them")
    events = ()
    if args.from_rrd is not None:
        from ..io.rrd import info

        if args.model is not None:  # the recording's model file, named here: its code runs
            load_model(args.model)
        stored = info(args.from_rrd)
        stored.require_plant()  # a recording without truth (on a measured log) has no plant to re-run: one line
        scenario, events = stored.scenario, stored.events
        check_events(events, source=args.from_rrd)  # a file whose changes cannot be re-run: one line now
    else:
        scenario = command_line_scenario(args.scenario, args.model)
    if args.export:
        check_export_path(args.export)
    from ..core.metrics import format_summary, summary
    from ..errors import RecordingError

    writer = None
    rec_error = None  # a recording that failed (disk full, ...): the run itself goes on
    with progress_bar(not args.quiet) as progress:
        try:
            with sigterm_as_interrupt():  # from before the writer exists: a SIGTERM at start is an interrupt too
                if args.rrd:
                    from ..io.rrd import RrdWriter

                    writer = RrdWriter(args.rrd, scenario)
                if writer is None:
                    traj = simulate_scenario(scenario, events=events, progress=progress, report=note)
                else:
                    try:
                        with writer:  # finalises the file on Ctrl-C / SIGTERM too
                            for ev in events:
                                writer.event(ev)
                            traj = simulate_scenario(
                                scenario, events=events, progress=progress, sinks=[writer], report=note
                            )
                            writer.close(summary(traj, args.tol))
                    except RecordingError as e:
                        rec_error = str(e)
        except KeyboardInterrupt:
            if writer is not None:
                t = writer.t_last if writer.t_last is not None else 0.0
                print(
                    f"rollobs: {writer.failure}"
                    if writer.failure
                    else f"rollobs: recording finalised up to t = {t:.4g} s: {args.rrd}",
                    file=sys.stderr,
                )
            raise
    if args.export:
        export(traj, args.export)
    print(format_summary(summary(traj, args.tol)))
    for name, v in traj.variants.items():  # on the same plant and measurements
        print(f"\nobserver variant {name!r}:\n" + format_summary(summary(v, args.tol)))
    if rec_error is not None:
        raise UserError(rec_error)
    return 0 if traj.status == "finished" else 1


def _read_recording(path: str):
    """(Trajectory, RecordingInfo) of an .rrd; a cut-short file warns on stderr."""
    import warnings

    from ..io.rrd import RecordingTruncated, load_recording

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", RecordingTruncated)
        traj, stored = load_recording(path)
    for w in caught:
        if issubclass(w.category, RecordingTruncated):
            print(f"rollobs: warning: {w.message}", file=sys.stderr)
    return traj, stored


def cmd_replay(args) -> int:
    """``rollobs replay FILE.rrd [--export F | --summary]``: the recorded series (at the
    recording rate) to F, and the run's summary; without options, the dashboard's
    playback. A recording without truth (a run on a measured log) gets the summary of
    an estimate (``estimate``'s) and a note that says what it lacks."""
    if args.model is not None:  # the recording's model file, named here: its code runs
        load_model(args.model)
    if not args.export and not args.summary:
        from .dashboard import play

        return play(args)
    traj, stored = _read_recording(args.file)
    lacks = stored.without_truth()
    if lacks:
        what = "the series and the summary" if args.export else "the summary"
        print(f"rollobs: note: {lacks}; {what} of the estimate only", file=sys.stderr)
    if args.export:
        export(traj, args.export)
    from ..core.metrics import estimate_summary, format_estimate_summary, format_summary, summary

    rate = float(stored.properties.get("record_rate") or 0.0) or (
        1.0 / float(np.median(np.diff(traj.t))) if len(traj.t) > 1 else float("nan")
    )
    what = (
        f"an estimate on a measured log with {stored.scenario.meta.name!r}"
        if lacks
        else repr(stored.scenario.meta.name)
    )
    print(
        f"recording of {what}: {len(traj.t)} frames at {rate:.4g} Hz, "
        f"t = {traj.t[0]:.4g} to {traj.t[-1]:.4g} s, {len(traj.events)} parameter change(s), "
        f"rollobs {stored.version}, schema {stored.schema}"
    )
    if lacks:  # ``estimate``'s summary: the one the writer stored (its window), else from the frames
        kept = stored.summary if isinstance(stored.summary, dict) and not stored.truncated else {}
        if "settled_at" in kept:
            print(format_estimate_summary(kept))
        else:
            s = estimate_summary(
                traj, window=float(kept.get("window", 1.0)), tol=args.tol, threshold=stored.scenario.run.pe_threshold
            )
            if traj.status == "truncated":  # not diverged, as estimate_summary calls every unfinished run
                s["status"] = "truncated"
            print("(summary from the recorded frames)")
            print(format_estimate_summary(s))
        return 0
    if isinstance(stored.summary, dict) and not stored.truncated:
        print(format_summary(stored.summary))
    else:
        print("(summary from the recorded frames)")
        print(format_summary(summary(traj, args.tol)))
    return 0


def cmd_figures(args) -> int:
    """``rollobs figures (SCENARIO | FILE.rrd) --out DIR``: the paper's figures, or on a
    recording without truth those of the estimate (``figures.plan`` says which)."""
    from ..io.figures import check_formats, draw, plan, require_matplotlib, split_profile_times

    formats = tuple(f.strip() for f in args.formats.split(",") if f.strip())
    require_matplotlib()
    check_formats(formats)
    try:
        times = [float(x) for x in args.profile_times.split(",") if x.strip()]
    except ValueError:
        raise UserError(f"--profile-times: expected numbers separated by commas, got {args.profile_times!r}") from None
    source = Path(args.source)
    lacks = None
    if source.suffix == ".rrd":
        if args.model is not None:
            load_model(args.model)
        traj, stored = _read_recording(args.source)
        lacks = stored.without_truth()
    else:
        scenario = command_line_scenario(args.source, args.model)
        with progress_bar(not args.quiet) as progress:
            traj = simulate_scenario(scenario, progress=progress)
    for t in split_profile_times(traj, times)[1]:
        print(
            f"rollobs: note: profile time {t:g} s is outside the run ({traj.t[0]:g} to {traj.t[-1]:g} s), left out",
            file=sys.stderr,
        )
    drawn, skipped = plan(traj)
    if skipped:
        stem = lacks or f"{args.source}: the run has no truth (no θ, X or z)"
        print(
            f"rollobs: note: {stem}; figures of the estimate only ({', '.join(drawn)}; "
            f"not {', '.join(skipped)}, which need the truth)",
            file=sys.stderr,
        )
    for path in draw(traj, Path(args.out), profile_times=times, formats=formats):
        print(path)
    return 0


def add_recording_parsers(sub) -> None:
    """``replay`` and ``figures``."""
    from .dashboard import add_net

    r = sub.add_parser(
        "replay",
        help="play a recorded .rrd back in the dashboard, or export its series",
        description="Without --export or --summary, serve the dashboard's playback of FILE.rrd "
        "and print its URL (open it in a browser; Ctrl-C stops). With --export or "
        "--summary, write the recorded series or print the run's summary, and exit.",
    )
    r.add_argument("file", help="an .rrd file written by `rollobs run --rrd` or the dashboard")
    r.add_argument(
        "--export",
        metavar="FILE",
        help="write the recorded series to FILE (.csv as `run --export`, or .npz), at the recording rate, "
        "instead of serving the dashboard",
    )
    r.add_argument(
        "--summary",
        action="store_true",
        help="print what the recording holds (frames, rate, parameter changes) and the run's summary "
        "instead of serving the dashboard",
    )
    add_tol(r)
    add_model(r, "the recording (its stored scenario names a model file)")
    add_net(r)
    r.set_defaults(func=cmd_replay)
    f = sub.add_parser(
        "figures",
        help="draw the paper's figures (PNG + SVG) from a scenario or a recording",
        description="Draw the paper's figures (θ̂ against θ, the error norms, the bristle profiles) "
        "into DIR: from a scenario, run headless first, or from the series of an .rrd "
        "recording. Prints each file's path. Needs the [plot] extra (matplotlib).",
    )
    f.add_argument("source", help="a bundled scenario's name, a scenario TOML file, or an .rrd recording")
    f.add_argument("--out", required=True, metavar="DIR", help="directory for the figures (created if missing)")
    f.add_argument(
        "--profile-times",
        default="0.01,1,5.5",
        metavar="T1,T2,...",
        help="times [s] of the bristle-profile snapshots (default 0.01,1,5.5)",
    )
    f.add_argument(
        "--formats",
        default="png,svg",
        metavar="F1,F2,...",
        help="the file formats to write, separated by commas: png, svg, pdf (default png,svg)",
    )
    f.add_argument("--quiet", action="store_true", help="no progress bar while a scenario runs")
    add_model(f, "the scenario, or read the recording,")
    f.set_defaults(func=cmd_figures)


def cmd_scenarios(args) -> int:
    for name, path in bundled().items():
        print(f"{name:<18} {describe(path)}")
    return 0


def add_parsers(sub) -> None:
    """``run`` and ``scenarios`` (the ones ``rollobs run`` needs without the rest)."""
    r = sub.add_parser(
        "run",
        help="run a scenario headless and print its summary",
        description="Run a scenario headless (no dashboard), or re-run a recording with --from, and "
        "print its summary: the status, the final θ̂ against θ, when θ̂ converged in each "
        "phase, and when the error norm settled. Exit status 1 if the run did not "
        "finish (e.g. diverged).",
    )
    r.add_argument("scenario", nargs="?", help=SCENARIO_HELP)
    r.add_argument(
        "--from",
        dest="from_rrd",
        metavar="FILE.rrd",
        help="re-run a recording: its stored scenario and parameter changes, to the same numbers",
    )
    r.add_argument("--export", metavar="FILE", help="write the series to FILE (.csv, or .npz with profiles)")
    r.add_argument(
        "--rrd",
        metavar="FILE.rrd",
        help="record the run to a Rerun file, for `rollobs replay` or Rerun's viewer (--export may be given too)",
    )
    add_tol(r)
    add_model(r, "the scenario (or, without one, the model's default scenario; with --from, the recording)")
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.set_defaults(func=cmd_run)
    s = sub.add_parser(
        "scenarios",
        help="list the bundled scenarios",
        description="List the bundled scenarios, one a line: the name, which every command that "
        "takes a scenario accepts in place of a TOML file, and its description.",
    )
    s.set_defaults(func=cmd_scenarios)
