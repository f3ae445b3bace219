"""Measurement logs (docs/logs.md): a CSV with a header row and one row per sample.

Columns (any order, others ignored): ``t`` [s], increasing, and the model's export
columns of U, Y1 and Y2, with its U_rate optional (else derived: ``core.measured``). For
the vehicle: ``delta_1``, ``delta_2`` [rad]; ``Y1_1``, ``Y1_2`` [m/s]; ``Y2_1``,
``Y2_2`` [m/s²]; optionally the steering rates ``ddelta_1``, ``ddelta_2`` [rad/s]. A
header may carry its unit in brackets (``t [s]``); a unit that differs from the
model's is refused. Every ``rollobs run --export`` CSV is a log of its model.

Empty or NaN cells are gaps: one no longer than ``max_gap`` seconds is bridged by
holding the last sample (and reported); a longer one, or a gap at the start, stops the
read, saying where. An incomplete last row (a file cut short) is dropped and reported.
Every refusal is one ``LogError`` line naming the file, and the row and column where
there is one.

A rollobs recording (``.rrd``) is a log too: its δ, Y1 and Y2 series at its recording
rate (``read_log`` takes either).
"""

from __future__ import annotations

import csv
import dataclasses
import math
import re
from pathlib import Path

import numpy as np

from ..core.measured import Measured
from ..errors import UserError
from ..models import DEFAULT, MODELS, Model

SERIES = ("U", "Y1", "Y2")  # Measured's series a log must have; U_rate it may have
MAX_GAP = 0.05  # [s] the longest gap bridged by holding the last sample
_HEADER = re.compile(r"^\s*(?P<name>[^\[\]]+?)\s*(?:\[(?P<unit>[^\]]*)\])?\s*$")


class LogError(UserError):
    """A measurement log that cannot be read, in one line."""


@dataclasses.dataclass(frozen=True, slots=True)
class Log:
    path: Path
    measured: Measured
    notes: tuple[str, ...]  # what was bridged or dropped, one line each


def columns(model: Model) -> tuple[dict[str, str], dict[str, str]]:
    """The columns a log of ``model`` needs and those it may have (all or none), each → its unit."""
    need = {"t": "s"} | {c.name: c.unit for key in SERIES for c in model.export if c.key == key}
    return need, {c.name: c.unit for c in model.export if c.key == "U_rate"}


def _columns(path: Path, header: list[str], model: Model) -> dict[str, int]:
    """Where each needed column is; a wrong unit or a missing column is a LogError."""
    found: dict[str, int] = {}
    need, optional = columns(model)
    known = need | optional
    for i, cell in enumerate(header):
        m = _HEADER.match(cell)
        if not m or m["name"] not in known:
            continue
        unit, want = m["unit"], known[m["name"]]
        if unit is not None and unit.strip() not in (want, want.replace("²", "^2")):
            raise LogError(f"{path}: column {cell.strip()!r}: the unit must be {want}, not {unit.strip()!r}")
        found.setdefault(m["name"], i)
    missing = [n for n in need if n not in found]
    if missing:
        why = (
            " (Y2 cannot be derived from Y1: θ enters the measurements only through Y2 − dY1/dt)"
            if any(n.startswith("Y2") for n in missing)
            else ""
        )
        raise LogError(f"{path}: no column {', '.join(missing)}{why}; a log needs {', '.join(need)} (docs/logs.md)")
    rates = [n for n in optional if n in found]
    if rates and len(rates) < len(optional):
        other = next(n for n in optional if n not in found)
        raise LogError(f"{path}: column {rates[0]} without {other}: give every input's rate or none")
    return found


def read_log(path: str | Path, max_gap: float = MAX_GAP, model: Model = MODELS[DEFAULT]) -> Log:
    """The log at ``path`` (a CSV of ``model``'s columns, or a rollobs ``.rrd``) as
    ``Measured`` samples (``LogError`` if it cannot be)."""
    if Path(path).suffix.lower() == ".rrd":
        return _recorded(Path(path))
    try:
        data = Path(path).read_bytes()
    except OSError as e:
        raise LogError(f"{path}: cannot read: {e.strerror}") from None
    return parse_log(data, path, max_gap, model)


def parse_log(data: bytes, path: str | Path, max_gap: float = MAX_GAP, model: Model = MODELS[DEFAULT]) -> Log:
    """``read_log`` of a log's bytes (``path`` names it in messages)."""
    path = Path(path)
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise LogError(f"{path}: not a text CSV (byte {e.start} is not UTF-8)") from None
    if "\x00" in text:
        raise LogError(f"{path}: not a text CSV (it holds NUL bytes)")
    rows = list(csv.reader(text.splitlines()))
    if not rows:
        raise LogError(f"{path}: empty file")
    cols = _columns(path, rows[0], model)
    names = list(cols)
    notes: list[str] = []
    body = rows[1:]
    if body and len(body[-1]) < len(rows[0]):
        notes.append(f"{path}: row {len(rows)} is incomplete (the file is cut short); dropped")
        body = body[:-1]
    values = np.empty((len(body), len(names)))
    for r, row in enumerate(body):
        line = r + 2  # the file's line: the header is line 1
        if len(row) < len(rows[0]):
            raise LogError(f"{path}, row {line}: {len(row)} fields, the header has {len(rows[0])}")
        for j, name in enumerate(names):
            cell = row[cols[name]].strip()
            try:
                values[r, j] = float(cell) if cell else math.nan
            except ValueError:
                raise LogError(f"{path}, row {line}, column {name}: {cell[:30]!r} is not a number") from None
    if len(values) < 2:
        raise LogError(f"{path}: {len(values)} samples; a log needs at least two")
    t = values[:, 0]
    bad_t = np.flatnonzero(~np.isfinite(t))
    if bad_t.size:
        raise LogError(f"{path}, row {bad_t[0] + 2}, column t: no time")
    back = np.flatnonzero(np.diff(t) <= 0)
    if back.size:
        r = back[0] + 1
        raise LogError(f"{path}, row {r + 2}, column t: t = {t[r]:g} s does not come after {t[r - 1]:g} s")
    for j, name in enumerate(names[1:], start=1):
        _bridge(path, name, t, values[:, j], max_gap, notes)
    series = {}
    for key in (*SERIES, "U_rate"):
        at = [names.index(c.name) for c in model.export if c.key == key and c.name in names]
        if at:
            series[key] = values[:, at]
    return Log(path, Measured(t=t - t[0], **series), tuple(notes))


def _recorded(path: Path) -> Log:
    """The δ, Y1 and Y2 series of a rollobs recording, at its recording rate."""
    import warnings

    from ..errors import RecordingError
    from .rrd import RecordingTruncated, read

    notes = []
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", RecordingTruncated)
            traj = read(path)
    except RecordingError as e:
        raise LogError(str(e)) from None
    notes += [f"{path}: {traj.message}" for w in caught if issubclass(w.category, RecordingTruncated)]
    if len(traj.t) < 2:
        raise LogError(f"{path}: {len(traj.t)} frames; a log needs at least two")
    t = np.asarray(traj.t, float)
    rate = traj.data.get("U_rate")
    return Log(
        path,
        Measured(
            t=t - t[0],
            U=np.asarray(traj.U, float),
            Y1=np.asarray(traj.Y1, float),
            Y2=np.asarray(traj.Y2, float),
            U_rate=None if rate is None else np.asarray(rate, float),
        ),
        tuple(notes),
    )


def _bridge(path: Path, name: str, t: np.ndarray, x: np.ndarray, max_gap: float, notes: list[str]) -> None:
    """Hold the last sample over each gap of ``x`` no longer than ``max_gap`` (in place)."""
    gap = ~np.isfinite(x)
    if not gap.any():
        return
    edges = np.flatnonzero(np.diff(np.concatenate([[0], gap.astype(int), [0]])))
    held = 0
    for a, b in zip(edges[::2], edges[1::2]):  # rows a … b−1 are missing
        if a == 0:
            raise LogError(f"{path}, row 2, column {name}: the log starts without a value")
        length = (t[b] if b < len(t) else t[-1]) - t[a - 1]
        if length > max_gap:
            raise LogError(
                f"{path}, rows {a + 2}–{b + 1}, column {name}: a gap of {length:g} s "
                f"(the longest bridged is {max_gap:g} s)"
            )
        x[a:b] = x[a - 1]
        held += b - a
    notes.append(f"{path}: column {name}: {held} missing samples held from the one before")
