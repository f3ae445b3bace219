"""``rollobs sweep``: a grid of variations of one scenario, run as batches."""

from __future__ import annotations

import argparse
import contextlib
import sys
import time
from pathlib import Path

from ..errors import UserError
from ..scenario import command_line_scenario
from ..sweep import SWEEP_COLUMNS_DOC, Interrupted, parse_vary, prepare, sweep, write_aggregate_csv, write_sweep_csv
from .common import SCENARIO_HELP, add_model, add_tol, note, progress_bar


def add_parser(sub) -> None:
    """Register ``rollobs sweep`` on the CLI's subparsers."""
    p = sub.add_parser(
        "sweep",
        help="run a grid of variations of a scenario as batches",
        description="Run every combination of the --vary values as batched runs of one scenario\n"
        "and write one CSV row per variation.",
        epilog=SWEEP_COLUMNS_DOC,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("scenario", help=SCENARIO_HELP)
    p.add_argument(
        "--vary",
        action="append",
        required=True,
        metavar="KEY=START:STOP:log|lin:N",
        help="a scenario key path (e.g. observer.Gamma, observer.Gamma[0], observer.rho, "
        "friction.theta_1[1], steering.<input>.amplitude[0], run.seed, observer.model.<key>; "
        "observer.model_error.<key>: the observer's <key> as a fraction off the plant's, 0.2 = +20 %%) "
        "and its values; several --vary make the full grid",
    )
    p.add_argument(
        "--export", metavar="FILE.csv", required=True, help="the sweep table to write (.csv; its columns below)"
    )
    add_tol(p)
    p.add_argument(
        "--batch-size",
        type=int,
        default=256,
        metavar="N",
        help="variations stepped together, one task each with --dask (default 256)",
    )
    p.add_argument(
        "--dask",
        metavar="ADDRESS",
        help="run the batches on a Dask cluster: 'local' (a LocalCluster, one worker per core) or a "
        "scheduler's address, e.g. tcp://host:8786 (needs the [dask] extra)",
    )
    p.add_argument(
        "--aggregate",
        metavar="KEY",
        help="one row per combination of the other --vary keys: mean, std, 5 %% and 95 %% quantiles of "
        "every metric over KEY's values (e.g. run.seed), and the count of failed runs",
    )
    add_model(p)
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_sweep)


def cmd_sweep(args) -> int:
    if not args.export.endswith(".csv"):
        raise UserError(f"{args.export}: the sweep table is written as .csv")
    if args.batch_size < 1:
        raise UserError("--batch-size must be ≥ 1")
    base = command_line_scenario(args.scenario, args.model)
    varies = [parse_vary(v) for v in args.vary]
    keys = [v.key for v in varies]
    if args.aggregate is not None and args.aggregate not in keys:
        raise UserError(f"--aggregate {args.aggregate}: not one of the --vary keys ({', '.join(keys)})")
    with contextlib.ExitStack() as stack:
        executor = None
        if args.dask is not None:
            from ..sweep.cluster import DaskExecutor

            executor = stack.enter_context(DaskExecutor(args.dask))
        # the first compilation (once ever) is not a run's time: done first, said apart
        compiling = prepare(base, varies, args.batch_size, report=note)
        t0 = time.perf_counter()
        try:
            with progress_bar(not args.quiet) as progress:
                rows = sweep(
                    base,
                    varies,
                    tol=args.tol,
                    batch_size=args.batch_size,
                    progress=progress,
                    report=note,
                    executor=executor,
                )
        except Interrupted as e:
            if e.rows:
                write(args, e.rows, keys)
            print(
                f"rollobs: warning: interrupted: {len(e.rows)} of {len(e.rows) + e.missing} variations "
                + (f"written to {args.export}, {e.missing} missing" if e.rows else "finished, nothing written"),
                file=sys.stderr,
            )
            raise KeyboardInterrupt from None
        wall = time.perf_counter() - t0
    write(args, rows, keys)
    bad = sum(r["status"] != "finished" for r in rows)
    print(
        f"{len(rows)} variations in {wall:.2f} s ({wall / len(rows):.3g} s per run) → {args.export}"
        + (f"; {bad} not finished" if bad else "")
        + (f"\n(and {compiling:.1f} s compiling the compiled engine before, first run only)" if compiling else "")
    )
    return 0 if not bad else 1


def write(args, rows: list[dict], keys: list[str]) -> None:
    try:
        if args.aggregate is None:
            write_sweep_csv(Path(args.export), rows, keys)
        else:
            write_aggregate_csv(Path(args.export), rows, keys, args.aggregate)
    except OSError as e:
        raise UserError(f"{args.export}: cannot write: {e.strerror}") from None
