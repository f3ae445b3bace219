"""What the commands share: the progress bar (tqdm, on a terminal only), SIGTERM as
Ctrl-C (so a recording is finalised either way), the ``--tol`` option."""

from __future__ import annotations

import contextlib
import signal
import sys
import threading
from collections.abc import Callable, Iterator

from ..core.metrics import CONVERGENCE_TOL


@contextlib.contextmanager
def progress_bar(enabled: bool) -> Iterator[Callable[[float], None]]:
    """A callback ``frac → None`` that draws a bar on stderr while the block runs; it
    draws nothing unless ``enabled`` and stderr is a terminal."""
    if not (enabled and sys.stderr.isatty()):
        yield lambda frac: None
        return
    from tqdm import tqdm

    with tqdm(total=100, unit="%", bar_format="{l_bar}{bar}| {elapsed}<{remaining}", leave=False) as bar:

        def update(frac: float) -> None:
            done = int(100 * frac)
            if done > bar.n:
                bar.update(done - bar.n)

        yield update


@contextlib.contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """Within the block, SIGTERM raises KeyboardInterrupt in the main thread, so that
    ``kill`` stops as cleanly as Ctrl-C (recordings finalised)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        raise KeyboardInterrupt

    old = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def note(message: str) -> None:
    """A one-line note on stderr (e.g. the compiled engine's "compiling (first run only)…")."""
    print(f"rollobs: {message}", file=sys.stderr, flush=True)


SCENARIO_HELP = "a bundled scenario's name (`rollobs scenarios` lists them) or a scenario TOML file"


def add_tol(parser) -> None:
    parser.add_argument(
        "--tol",
        type=float,
        default=CONVERGENCE_TOL,
        help=f"relative tolerance of θ̂ convergence (default {CONVERGENCE_TOL:g})",
    )


def add_model(parser, what: str = "the scenario") -> None:
    """``--model FILE.py``: a model file (docs/models.md), whose code runs because the
    command line names it; a scenario's ``[model] path`` must name the same file."""
    parser.add_argument(
        "--model",
        metavar="FILE.py",
        help=f"run {what} on the model of a Python model file (docs/models.md); its code runs, "
        "so only a file named here is loaded (a scenario's [model] path must name the same one)",
    )
