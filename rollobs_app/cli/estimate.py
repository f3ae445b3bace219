"""``rollobs estimate``: the estimator and the adaptive observer on measurement logs."""

from __future__ import annotations

import contextlib
import functools
import sys
from pathlib import Path

from ..errors import UserError
from ..io.export import check_export_path, export, write_rows
from ..io.logs import MAX_GAP, read_log
from ..scenario import command_line_scenario, estimate_log, unused_on_a_log
from .common import add_model, note, progress_bar, sigterm_as_interrupt


def cmd_estimate(args) -> int:
    scenario = command_line_scenario(args.scenario, args.model)
    if args.export:
        check_export_path(args.export)
    if len(args.logs) > 1 and (args.export or args.rrd):
        raise UserError(
            f"estimate: --{'export' if args.export else 'rrd'} takes one log; for several, --summary TABLE.csv"
        )
    if args.rrd and Path(args.rrd).suffix != ".rrd":
        raise UserError(f"{args.rrd}: --rrd must be an .rrd file")
    if args.summary and Path(args.summary).suffix != ".csv":
        raise UserError(f"{args.summary}: --summary must be a .csv file")
    if args.dask and len(args.logs) == 1:
        raise UserError("estimate: --dask runs several logs, one task each")
    unused = unused_on_a_log(scenario)
    if unused:
        print(
            f"rollobs: note: {args.scenario}: not used on a log (there is no plant to simulate): {', '.join(unused)}",
            file=sys.stderr,
        )
    if len(args.logs) == 1 and not args.summary:
        return _one(args, scenario)
    return _many(args, scenario)


def _one(args, scenario) -> int:
    """One log: its summary printed, its series exported."""
    from ..core.metrics import estimate_summary, format_estimate_summary

    log = read_log(args.logs[0], args.max_gap, scenario.model.model)
    for line in log.notes:
        print(f"rollobs: warning: {line}", file=sys.stderr)
    summarise = functools.partial(estimate_summary, window=args.window, threshold=scenario.run.pe_threshold)
    with progress_bar(not args.quiet) as progress, sigterm_as_interrupt():
        if not args.rrd:
            traj = estimate_log(scenario, log.measured, progress=progress, report=note)
        else:  # the same blueprint, without the truth's series; finalised on Ctrl-C too
            from ..io.rrd import RrdWriter

            with RrdWriter(args.rrd, scenario, truth=False) as writer:
                traj = estimate_log(scenario, log.measured, progress=progress, sinks=[writer], report=note)
                writer.close(summarise(traj))
    s = summarise(traj)
    if args.export:
        export(traj, args.export)
    print(format_estimate_summary(s))
    for name, v in traj.variants.items():  # on the same log
        print(f"\nobserver variant {name!r}:\n" + format_estimate_summary(summarise(v)))
    return 0 if s["status"] == "ok" else 1


def _many(args, scenario) -> int:
    """One row per log (``sweep.logs``), here or on a Dask cluster, into --summary."""
    from ..sweep.logs import estimate_rows, log_columns

    def done(row: dict) -> None:
        if row["status"] == "unreadable":
            print(f"rollobs: error: {row['message']}", file=sys.stderr)
        elif not args.quiet:
            theta = ", ".join(f"{row[c]:.4f}" for c in log_columns(scenario) if c.startswith("theta_hat_"))
            print(f"{row['log']}: {row['status']}, final θ̂ = [{theta}]")

    with contextlib.ExitStack() as stack:
        executor = None
        if args.dask is not None:
            from ..sweep.cluster import DaskExecutor

            executor = stack.enter_context(DaskExecutor(args.dask))
        rows = estimate_rows(
            scenario, args.logs, max_gap=args.max_gap, window=args.window, executor=executor, done=done
        )
    if args.summary:
        try:
            cols = log_columns(scenario)
            write_rows(args.summary, cols, [[r.get(c, "") for c in cols] for r in rows])
        except OSError as e:
            raise UserError(f"{args.summary}: cannot write: {e.strerror}") from None
    return 0 if all(r["status"] == "ok" for r in rows) else 1


def add_parser(sub) -> None:
    e = sub.add_parser(
        "estimate",
        help="run the estimator and the observer on measurement logs (docs/logs.md)",
        description="Run the estimator and the adaptive observer on measurement logs (CSV, "
        "docs/logs.md), with the model, the gains and the numerics of --scenario. One "
        "log: its summary (final θ̂, its spread, the PE level, a status); several: a line "
        "each, and a table with --summary. Exit status 1 if a log's status is not ok.",
    )
    e.add_argument("logs", nargs="+", metavar="LOG", help="a measurement log (.csv); several give one row each")
    e.add_argument(
        "--scenario",
        required=True,
        help="the model, the observer's gains and the numerics: a bundled scenario's name "
        "(`rollobs scenarios` lists them) or a scenario TOML file",
    )
    e.add_argument("--export", metavar="FILE", help="write θ̂, X̂, the measurements and the PE level (.csv or .npz)")
    e.add_argument(
        "--rrd",
        metavar="FILE.rrd",
        help="record θ̂, X̂, ẑ, the measurements and the PE level to a Rerun file (no truth series)",
    )
    e.add_argument("--summary", metavar="TABLE.csv", help="one row per log: final θ̂, its spread, PE level, status")
    e.add_argument(
        "--window",
        type=float,
        default=1.0,
        metavar="S",
        help="the last window for θ̂'s spread and settling [s] (default 1)",
    )
    e.add_argument(
        "--max-gap",
        type=float,
        default=MAX_GAP,
        metavar="S",
        help=f"the longest gap of missing samples held over [s] (default {MAX_GAP:g})",
    )
    e.add_argument(
        "--dask",
        metavar="ADDRESS",
        help="run the logs on a Dask cluster, one task each: 'local' or a scheduler's address (needs the [dask] extra)",
    )
    add_model(e, "the estimator and the observer")
    e.add_argument("--quiet", action="store_true", help="no progress bar, no line per log")
    e.set_defaults(func=cmd_estimate)
