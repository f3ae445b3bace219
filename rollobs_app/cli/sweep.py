"""``rollobs sweep``: a grid of variations of one scenario, run as batches."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from ..errors import UserError
from ..scenario import load, resolve
from ..sweep import SWEEP_COLUMNS_DOC, parse_vary, sweep, write_sweep_csv
from .common import add_tol, progress_bar


def add_parser(sub) -> None:
    """Register ``rollobs sweep`` on the CLI's subparsers."""
    p = sub.add_parser("sweep", help="run a grid of variations of a scenario as batches",
                       description="Run every combination of the --vary values as batched runs of one "
                                   "scenario and write one CSV row per variation.",
                       epilog=SWEEP_COLUMNS_DOC, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scenario", help="a scenario TOML file or the name of a bundled one")
    p.add_argument("--vary", action="append", required=True, metavar="KEY=START:STOP:log|lin:N",
                   help="a scenario key path (e.g. observer.Gamma, observer.Gamma[0], observer.rho, "
                        "friction.theta_1[1], steering.front.amplitude[0], run.seed) and its values; "
                        "several --vary make the full grid")
    p.add_argument("--export", metavar="FILE.csv", required=True, help="write the sweep table here")
    add_tol(p)
    p.add_argument("--batch-size", type=int, default=256, help="variations stepped together (default 256)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_sweep)


def cmd_sweep(args) -> int:
    if not args.export.endswith(".csv"):
        raise UserError(f"{args.export}: the sweep table is written as .csv")
    if args.batch_size < 1:
        raise UserError("--batch-size must be ≥ 1")
    base = load(resolve(args.scenario))
    varies = [parse_vary(v) for v in args.vary]
    t0 = time.perf_counter()
    with progress_bar(not args.quiet) as progress:
        variations, rows = sweep(base, varies, tol=args.tol, batch_size=args.batch_size, progress=progress)
    wall = time.perf_counter() - t0
    try:
        write_sweep_csv(Path(args.export), rows, [v.key for v in varies])
    except OSError as e:
        raise UserError(f"{args.export}: cannot write: {e.strerror}") from None
    bad = sum(r["status"] != "finished" for r in rows)
    print(f"{len(rows)} variations in {wall:.2f} s ({wall / len(rows):.3g} s per run) → {args.export}"
          + (f"; {bad} not finished" if bad else ""))
    return 0 if not bad else 1
