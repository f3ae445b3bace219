"""``rollobs estimate``: the estimator and the adaptive observer on measurement logs."""

from __future__ import annotations

import sys
from pathlib import Path

from ..errors import UserError
from ..io.export import check_export_path, export, write_rows
from ..io.logs import MAX_GAP, LogError, read_log
from ..scenario import estimate_log, load, resolve, unused_on_a_log
from .common import progress_bar

SUMMARY_COLUMNS = ("log", "status", "theta_hat_1", "theta_hat_2", "spread_1", "spread_2", "settled_at", "pe_level",
                   "t_end", "message")


def cmd_estimate(args) -> int:
    from ..core.metrics import estimate_summary, format_estimate_summary

    scenario = load(resolve(args.scenario))
    if args.export:
        check_export_path(args.export)
        if len(args.logs) > 1:
            raise UserError("estimate: --export takes one log; for several, --summary TABLE.csv")
    if args.summary and Path(args.summary).suffix != ".csv":
        raise UserError(f"{args.summary}: --summary must be a .csv file")
    unused = unused_on_a_log(scenario)
    if unused:
        print(f"rollobs: note: {args.scenario}: not used on a log (there is no plant to simulate): "
              f"{', '.join(unused)}", file=sys.stderr)
    single = len(args.logs) == 1
    rows, worst = [], 0
    for path in args.logs:
        try:
            log = read_log(path, args.max_gap)
        except LogError as e:
            if single:
                raise
            print(f"rollobs: error: {e}", file=sys.stderr)
            rows.append(dict(log=path, status="unreadable", message=str(e)))
            worst = 1
            continue
        for line in log.notes:
            print(f"rollobs: warning: {line}", file=sys.stderr)
        with progress_bar(not args.quiet and single) as progress:
            traj = estimate_log(scenario, log.measured, progress=progress)
        s = estimate_summary(traj, window=args.window)
        if single:
            if args.export:
                export(traj, args.export)
            print(format_estimate_summary(s))
        elif not args.quiet:
            print(f"{path}: {s['status']}, final θ̂ = [{', '.join(f'{x:.4f}' for x in s['theta_hat_final'])}]")
        rows.append(dict(log=path, status=s["status"], theta_hat_1=s["theta_hat_final"][0],
                         theta_hat_2=s["theta_hat_final"][1], spread_1=s["spread"][0], spread_2=s["spread"][1],
                         settled_at="" if s["settled_at"] is None else s["settled_at"], pe_level=s["pe_level"],
                         t_end=s["t_end"], message="; ".join([*log.notes, *([s["message"]] if s["message"] else [])])))
        worst = max(worst, 0 if s["status"] == "ok" else 1)
    if args.summary:
        try:
            write_rows(args.summary, SUMMARY_COLUMNS, [[r.get(c, "") for c in SUMMARY_COLUMNS] for r in rows])
        except OSError as e:
            raise UserError(f"{args.summary}: cannot write: {e.strerror}") from None
    return worst


def add_parser(sub) -> None:
    e = sub.add_parser("estimate", help="run the estimator and the observer on measurement logs (docs/logs.md)")
    e.add_argument("logs", nargs="+", metavar="LOG", help="a measurement log (.csv); several give one row each")
    e.add_argument("--scenario", required=True,
                   help="the vehicle, the observer's gains and the numerics (a TOML file or a bundled name)")
    e.add_argument("--export", metavar="FILE", help="write θ̂, X̂, the measurements and the PE level (.csv or .npz)")
    e.add_argument("--summary", metavar="TABLE.csv", help="one row per log: final θ̂, its spread, PE level, status")
    e.add_argument("--window", type=float, default=1.0, metavar="S",
                   help="the last window for θ̂'s spread and settling [s] (default 1)")
    e.add_argument("--max-gap", type=float, default=MAX_GAP, metavar="S",
                   help=f"the longest gap of missing samples held over [s] (default {MAX_GAP:g})")
    e.add_argument("--quiet", action="store_true", help="no progress bar")
    e.set_defaults(func=cmd_estimate)
