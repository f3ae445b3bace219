"""The command line: ``rollobs …``, the only package that imports argparse; nothing
imports it (``rollobs_app.__main__`` and the console script call ``main``). One
module per command: ``run`` (run, scenarios, replay's export, figures), ``dashboard``
(serve, replay), ``sweep``, ``bench``; ``common`` what they share."""

from __future__ import annotations

import argparse
import sys

from .. import __version__
from ..errors import UserError
from . import run


def parser(full: bool = True) -> argparse.ArgumentParser:
    """The command's parser; ``full=False`` leaves out the subcommands of other modules."""
    p = argparse.ArgumentParser(
        prog="rollobs",
        description="Adaptive boundary observers of rolling-contact systems.",
        epilog="`rollobs COMMAND --help` tells what a command does and lists its options.",
    )
    p.add_argument("--version", action="version", version=f"rollobs {__version__}")
    sub = p.add_subparsers(dest="command", required=True)
    run.add_parsers(sub)
    if not full:
        return p
    from . import bench, dashboard, estimate, sweep  # rollobs bench, serve/replay, estimate, sweep

    sweep.add_parser(sub)
    estimate.add_parser(sub)
    bench.add_parser(sub)
    dashboard.add_parser(sub)
    run.add_recording_parsers(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["run"]:  # without importing the other subcommands' modules (bench, sweep, dashboard)
        args, extra = parser(full=False).parse_known_args(argv)
        if extra:  # the full parser's error, with its usage line
            parser().parse_args(argv)
    else:
        args = parser().parse_args(argv)
    try:
        return args.func(args)
    except UserError as e:  # every user-facing error (errors.py)
        print(f"rollobs: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("rollobs: interrupted", file=sys.stderr)
        return 130
    except Exception as e:  # a model file's own code (docs/models.md), failing in a run: one line
        from ..models.files import blame

        line = blame(e)
        if line is None:
            raise
        print(f"rollobs: error: {line}", file=sys.stderr)
        return 2
