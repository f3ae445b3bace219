"""``rollobs bench``: the benchmark's sections, printed as Markdown tables."""

from __future__ import annotations

import json
from pathlib import Path

from ..bench import registry
from ..bench.accuracy import default_cache_dir
from ..bench.registry import QUICK_DURATION
from ..errors import UserError


def add_parser(sub) -> None:
    p = sub.add_parser("bench", help="accuracy against cost, batched runs (prints Markdown tables)")
    p.add_argument("--json", metavar="FILE", help="also write the figures as JSON")
    p.add_argument("--quick", action="store_true", help=f"a short smoke run ({QUICK_DURATION:g} s of the paper run, fewer rows; not the figures)")
    p.add_argument("--only", action="append", metavar="SECTION",
                   help="run only this section (accuracy, batch, targets, ...); repeatable")
    p.add_argument("--cache-dir", metavar="DIR", help=f"where the reference is cached (default {default_cache_dir()})")
    p.add_argument("--refresh-reference", action="store_true", help="recompute the cached reference")
    p.set_defaults(func=cmd_bench)


def cmd_bench(args) -> int:
    # here, not at the top: importing the runner imports every section (the dashboard's
    # brings websockets), which the other subcommands' start-up need not pay
    from ..bench.run import _json_default, report, run_bench, to_json

    if args.only:
        unknown = [s for s in args.only if s not in registry.SECTIONS]
        if unknown:
            raise UserError(f"--only: unknown section {', '.join(unknown)} (known: {', '.join(registry.SECTIONS)})")
    result = run_bench(quick=args.quick, cache_dir=args.cache_dir, refresh_reference=args.refresh_reference,
                       only=args.only)
    print(report(result))
    if args.json:
        try:
            Path(args.json).write_text(json.dumps(to_json(result), indent=1, default=_json_default) + "\n",
                                       encoding="utf-8")
        except OSError as e:
            raise UserError(f"{args.json}: cannot write: {e.strerror}") from None
    return 0
