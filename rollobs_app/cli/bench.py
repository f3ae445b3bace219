"""``rollobs bench``: the benchmark's sections, printed as Markdown tables."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from ..bench import registry
from ..bench.accuracy import default_cache_dir
from ..bench.registry import QUICK_DURATION
from ..errors import UserError


def sections() -> list[str]:
    """The bench's sections in the order they run, from the registry. Importing the
    runner registers them (it imports every section, the dashboard's brings viser:
    ~0.3 s, which the other subcommands' start-up need not pay, so only the bench
    and its help call this)."""
    from ..bench import run  # noqa: F401 — importing registers the sections

    return [s.name for s in sorted(registry.SECTIONS.values(), key=lambda s: s.order)]


def _only_help(names: list[str] | None = None) -> str:
    return "run only this section" + (f", one of: {', '.join(names)}" if names else "") + "; repeatable"


class _Help(argparse.Action):
    """``-h, --help``: the help, with --only's sections from the registry filled in first."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, **kw):
        super().__init__(option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS, nargs=0, **kw)
        self.only: argparse.Action | None = None  # --only's, set once it exists

    def __call__(self, parser, namespace, values, option_string=None):
        self.only.help = _only_help(sections())
        parser.print_help()
        parser.exit()


def add_parser(sub) -> None:
    p = sub.add_parser(
        "bench",
        help="benchmark: accuracy against cost, batches, recording, the dashboard, Dask (prints Markdown tables)",
        description="Measure accuracy against cost on the paper run, batched runs, recording, the "
        "dashboard in headless Chromium (needs the [bench] extra and Chromium) and Dask, "
        "and print the figures as Markdown tables on stdout (progress on stderr).",
        add_help=False,
    )
    help_ = p.add_argument("-h", "--help", action=_Help, help="show this help message and exit")
    p.add_argument("--json", metavar="FILE", help="also write the figures to FILE as JSON")
    p.add_argument(
        "--quick",
        action="store_true",
        help=f"a short smoke run ({QUICK_DURATION:g} s of the paper run, fewer rows; not the figures)",
    )
    help_.only = p.add_argument("--only", action="append", metavar="SECTION", help=_only_help())
    p.add_argument(
        "--cache-dir",
        metavar="DIR",
        help=f"where the accuracy section's reference is cached (default {default_cache_dir()})",
    )
    p.add_argument(
        "--refresh-reference",
        action="store_true",
        help="recompute the accuracy section's converged reference instead of reading the cached one",
    )
    p.set_defaults(func=cmd_bench)


def cmd_bench(args) -> int:
    # here, not at the top: importing the runner imports every section (see ``sections``)
    from ..bench.run import _json_default, report, run_bench, to_json

    if args.only:
        known = sections()
        unknown = [s for s in args.only if s not in known]
        if unknown:
            raise UserError(f"--only: unknown section {', '.join(unknown)} (known: {', '.join(known)})")
    result = run_bench(
        quick=args.quick, cache_dir=args.cache_dir, refresh_reference=args.refresh_reference, only=args.only
    )
    print(report(result))
    if args.json:
        try:
            Path(args.json).write_text(
                json.dumps(to_json(result), indent=1, default=_json_default) + "\n", encoding="utf-8"
            )
        except OSError as e:
            raise UserError(f"{args.json}: cannot write: {e.strerror}") from None
    return 0
