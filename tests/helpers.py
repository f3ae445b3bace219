"""What the tests share: the two ways to run the command line, the short-scenario
factory, the polling wait and the CSV-rows assertion (tests/conftest.py has the
fixtures and the tiers)."""

from __future__ import annotations

import contextlib
import io
import os
import subprocess
import sys
import tempfile
import time
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


class Result(NamedTuple):
    """What a command gave: its exit status and what it wrote (also ``code, out, err``)."""

    returncode: int
    stdout: str
    stderr: str


def rollobs_process(*args, cwd=None, timeout: float = 120, env=None) -> subprocess.CompletedProcess:
    """``rollobs *args`` in a new process (``python -m rollobs_app``): for what only a real
    process shows (its exit status on a signal, Ctrl-C, a server, another environment)."""
    return subprocess.run(
        [sys.executable, "-m", "rollobs_app", *map(str, args)],
        capture_output=True,
        text=True,
        cwd=cwd or ROOT,
        timeout=timeout,
        env=env,
    )


def rollobs(*args, cwd=None) -> Result:
    """``rollobs *args`` in this process (``rollobs_app.cli.main``), in ``cwd`` (the
    repository by default), as a subprocess would see it: stdout and stderr captured at
    the file descriptors (so what Rust or C writes counts too), warnings printed to
    stderr, argparse's exits as exit statuses."""
    from rollobs_app.cli import main

    old_cwd = os.getcwd()
    with tempfile.TemporaryFile() as fout, tempfile.TemporaryFile() as ferr:
        sys.stdout.flush()
        sys.stderr.flush()
        saved = os.dup(1), os.dup(2)
        os.dup2(fout.fileno(), 1)
        os.dup2(ferr.fileno(), 2)
        py_out = io.TextIOWrapper(io.FileIO(os.dup(1), "w"), encoding="utf-8", write_through=True)
        py_err = io.TextIOWrapper(io.FileIO(os.dup(2), "w"), encoding="utf-8", write_through=True)
        try:
            os.chdir(cwd or ROOT)
            with contextlib.redirect_stdout(py_out), contextlib.redirect_stderr(py_err), warnings.catch_warnings():
                warnings.resetwarnings()  # a new process's filters: warnings shown once, on stderr
                for quiet in (DeprecationWarning, PendingDeprecationWarning, ImportWarning, ResourceWarning):
                    warnings.simplefilter("ignore", quiet)
                warnings.showwarning = lambda message, category, filename, lineno, file=None, line=None: (
                    sys.stderr.write(warnings.formatwarning(message, category, filename, lineno, line))
                )
                try:
                    code = main([str(a) for a in args])
                except SystemExit as e:  # argparse: --help, --version, a usage error
                    code = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
        finally:
            os.chdir(old_cwd)
            py_out.close()
            py_err.close()
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            os.close(saved[0])
            os.close(saved[1])
        fout.seek(0)
        ferr.seek(0)
        return Result(int(code or 0), fout.read().decode("utf-8", "replace"), ferr.read().decode("utf-8", "replace"))


def short(
    duration: float = 0.5, toml: str = "", *, base: str | None = None, fine: bool = False, edits: dict | None = None
):
    """A short run: the schema's defaults (the paper's run) with the TOML text ``toml``,
    or the bundled scenario ``base``, for ``duration`` s; ``fine``: on a 1 ms grid with 32
    segments a step (the grid the golden files and the live tests count steps on);
    ``edits`` on top (scenario keys)."""
    from rollobs_app import scenario as sc

    if base is None:
        numerics = "" if "[numerics]" in toml or not fine else "[numerics]\ndt = 1e-3\nsegments_per_step = 32\n"
        s = sc.loads(f'[meta]\nname = "short"\n[run]\nduration = {duration}\n{toml}\n{numerics}')
    else:
        s = sc.load(sc.resolve(base)).edits({"run.duration": duration})
        if fine:
            s = s.edits({"numerics.dt": 1e-3, "numerics.segments_per_step": 32})
    return s.edits(edits) if edits else s


def scenario_file(tmp_path: Path, scenario, name: str = "short.toml") -> Path:
    """``scenario`` (a Scenario, or TOML text) written to ``tmp_path / name``."""
    path = tmp_path / name
    path.write_text(scenario if isinstance(scenario, str) else scenario.dumps())
    return path


def wait_for(
    pred: Callable[[], object], timeout: float = 60.0, step: float = 0.01, sleep: Callable[[float], None] = time.sleep
) -> bool:
    """Poll ``pred`` until it holds (True, as soon as it does) or ``timeout`` s pass
    (False). The deadline is for a loaded machine; ``sleep`` waits between polls (a
    page's own wait in the browser tests)."""
    deadline = time.monotonic() + timeout
    while True:
        if pred():
            return True
        if time.monotonic() >= deadline:
            return False
        sleep(step)


def assert_csv_rows(path: Path, rows: int, header: list[str] | None = None, starts: str | None = None) -> list[str]:
    """The CSV at ``path`` has a header line and ``rows`` data rows (and that ``header``,
    or a header that ``starts`` so); its lines."""
    lines = Path(path).read_text().splitlines()
    assert lines, f"{path} is empty"
    if header is not None:
        assert lines[0].split(",") == list(header), lines[0]
    if starts is not None:
        assert lines[0].startswith(starts), lines[0]
    assert len(lines) == 1 + rows, (len(lines) - 1, rows)
    return lines


def assert_one_line_error(result: Result, *names: str) -> str:
    """The command failed with status 2 and a single ``rollobs: error: …`` line, no
    traceback, naming each of ``names``; that line."""
    err = result.stderr.strip()
    assert result.returncode == 2 and "Traceback" not in err and "\n" not in err, (result.returncode, err)
    assert err.startswith("rollobs: error: ") and all(n in err for n in names), err
    return err
