"""The one writer of CSV tables (the csv module, streamed in chunks) and the NPZ export.

Numbers are written with 10 significant digits (``%.10g``), strings as they are
(quoted by the csv module where they must be). A CSV has one header row of column
names and one row per sample; lines end in ``\\n``.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

from ..core.outputs import Trajectory
from ..errors import UserError

CHUNK = 4096  # rows formatted at a time: the table is never held as Python floats whole
NUMBER = "%.10g"


def _cell(x) -> str:
    return x if isinstance(x, str) else NUMBER % x


def write_rows(path: str | Path, columns: Sequence[str], rows: Iterable[Sequence]) -> None:
    """A CSV of ``rows`` (each a sequence of numbers and strings) under ``columns``."""
    with open(path, "w", encoding="utf-8", newline="") as f:
        _rows_into(f, columns, rows)


def rows_bytes(columns: Sequence[str], rows: Iterable[Sequence]) -> bytes:
    """``write_rows``'s CSV as bytes (a download)."""
    out = io.StringIO()
    _rows_into(out, columns, rows)
    return out.getvalue().encode("utf-8")


def _rows_into(out, columns: Sequence[str], rows: Iterable[Sequence]) -> None:
    w = csv.writer(out, lineterminator="\n")
    w.writerow(columns)
    w.writerows([_cell(x) for x in row] for row in rows)


def write_table(out, names: Sequence[str], columns: Sequence[np.ndarray]) -> None:
    """Equal-length numeric columns as CSV into the text stream ``out``: the header
    through the csv module; the numbers, which never need quoting, ``CHUNK`` rows at a
    time with one %-format per chunk (5× faster than formatting cell by cell)."""
    csv.writer(out, lineterminator="\n").writerow(names)
    line = ",".join([NUMBER] * len(names)) + "\n"
    n = len(columns[0]) if len(columns) else 0
    for i in range(0, n, CHUNK):
        chunk = np.column_stack([np.asarray(c[i : i + CHUNK], dtype=float) for c in columns])
        out.write((line * len(chunk)) % tuple(chunk.ravel().tolist()))


def write_csv(path: str | Path, series: dict[str, np.ndarray]) -> None:
    """Named series of equal length, one column each (the ``run --export`` CSV)."""
    with open(path, "w", encoding="utf-8", newline="") as f:
        write_table(f, list(series), list(series.values()))


def csv_bytes(names: Sequence[str], table: np.ndarray) -> bytes:
    """The CSV of a numeric table (rows × columns) as bytes (a download)."""
    out = io.StringIO()
    write_table(out, names, list(np.asarray(table, dtype=float).reshape(-1, len(names)).T))
    return out.getvalue().encode("utf-8")


def check_export_path(path: str | Path) -> Path:
    path = Path(path)
    if path.suffix not in (".csv", ".npz"):
        raise UserError(f"{path}: export format must be .csv or .npz")
    return path


def export(traj: Trajectory, path: str | Path) -> None:
    """CSV: one column per scalar series, header row of their names. NPZ: the series
    plus the profiles z, z_hat (time × component × ξ), xi and the planar pose, those
    the run has (a run on a measured log has no z and no pose: no truth).
    A path that cannot be written is one ``UserError`` line."""
    path = check_export_path(path)
    series = traj.series()
    try:
        if path.suffix == ".npz":
            arrays = {k: traj.data[k] for k in ("z", "z_hat", "pose") if k in traj.data}
            np.savez_compressed(path, **series, xi=traj.xi, **arrays)
        else:
            write_csv(path, series)
    except OSError as e:
        raise UserError(f"{path}: cannot write: {e.strerror}") from None
