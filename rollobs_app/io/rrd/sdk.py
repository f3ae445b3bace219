"""The Rerun SDK (rerun-sdk 0.41), imported on first use, and the one-line form of its
errors. The modules of ``io.rrd`` reach rerun only through ``_rr``."""

from __future__ import annotations

import os

# Rerun's file sink logs its write errors from its own thread ("Failed to write log
# stream ...", "Failed to flush previous sink"); the writer finds them and reports them
# in one line of its own, so those two log targets are silenced.
_RUST_LOG = "warn,re_log_encoding=off,re_sdk::recording_stream=off"


def _rr():
    """rerun, imported on first use. Its Rust logger reads RUST_LOG once, at import:
    unless the user set it, it is ``_RUST_LOG`` for that import and removed right after,
    so child processes (``rerun rrd verify``, a viewer) log as usual."""
    import sys

    if "rerun" not in sys.modules and "RUST_LOG" not in os.environ:
        os.environ["RUST_LOG"] = _RUST_LOG
        try:
            import rerun  # noqa: F401
        finally:
            os.environ.pop("RUST_LOG", None)
    import rerun as rr

    return rr


def _rrd_reader():
    _rr()
    from rerun.chunk import RrdReader

    return RrdReader


def _first_line(e: BaseException) -> str:
    """An error's message, first line only (Rerun's run over several), at most 200 characters."""
    return (str(e).splitlines() or [type(e).__name__])[0][:200]
