"""The reader of a recording (.rrd): ``read``, ``load_recording``, ``info``,
``recordings``, ``resimulate``; it reads the layout of ``layout``.

``read`` raises ``RecordingError`` (str() is one line) for: a missing file, a file that
is not a Rerun recording, corrupt chunks, another application's recording, a
recording without ``sim_time``, a newer schema, stored properties that are not UTF-8
text or not valid JSON. A file without footer (the writing process was killed, or the
file was cut) is read as far as it goes: the Trajectory's ``status`` is
``"truncated"``, its ``message`` says up to which time, and a ``RecordingTruncated``
warning (``warnings`` module) says the same.
"""

from __future__ import annotations

import json
import struct
import tempfile
import tomllib
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ...core.outputs import Trajectory
from ...core.problem import Event
from ...errors import RecordingError, ScenarioError
from ...scenario import loads, simulate_scenario, steering_rates
from .layout import APPLICATION_ID, SCHEMA_VERSION, TIMELINE, profiles, scalars, variant_entities
from .sdk import _first_line, _rrd_reader


class RecordingTruncated(UserWarning):
    """A recording without footer, read as far as it goes."""


@dataclass
class RecordingInfo:
    """The properties of a recording: what it re-simulates from."""

    path: Path
    application_id: str
    recording_id: str
    schema: int
    version: str
    seed: int
    scenario: Any  # the Scenario
    toml: str
    events: list[Event] = field(default_factory=list)
    summary: dict | None = None
    end: dict | None = None  # {status, t_end, frames}; None if the file was cut short
    truncated: bool = False
    properties: dict = field(default_factory=dict)
    truth: bool = True  # false: a run on a measured log (``estimate --rrd``, the dashboard on a log)

    def without_truth(self) -> str | None:
        """None for a recording with a plant; else what it lacks, as the stem of a one-line
        note: "FILE: a recording without truth (a run on a measured log): no θ, X or z"."""
        if self.truth:
            return None
        return f"{self.path}: a recording without truth (a run on a measured log): no θ, X or z"

    def require_plant(self) -> None:
        """A recording re-simulates only with a plant: ``RecordingError`` (one line) for one
        without truth, which holds measurements instead (and is itself a log)."""
        if not self.truth:
            raise RecordingError(
                f"{self.path}: a recording without truth (a run on a measured log) has no "
                f"plant to re-simulate; it is a log: `rollobs estimate {self.path} "
                f"--scenario SCENARIO` runs the observer on it again"
            )


_MESSAGE_KINDS = {0, 1, 2, 3}  # end of stream, store info, Arrow chunk, blueprint activation


def _scan_cut(data: bytes) -> int | None:
    """If an RRD stream ends inside a message (a killed writer), the length of the part
    that holds only whole messages; else None. RRD framing of rerun 0.41: a 12-byte
    header ("RRF2", version, options), then messages of u64 kind, u64 length, payload;
    kind 0 ends the stream and carries the footer (the manifest), then a short trailer.
    Called only when Rerun says the file ends too early."""
    if data[:4] != b"RRF2":
        return None
    off = 12
    while off + 16 <= len(data):
        kind, length = struct.unpack_from("<QQ", data, off)
        if kind not in _MESSAGE_KINDS:  # no message header where one should be: corrupt, not cut
            return None
        if kind == 0:  # cut inside the footer: every message before it is whole
            return off
        if off + 16 + length > len(data):
            return off
        off += 16 + length
    return off if off < len(data) else None


class _Chunks:
    """All chunks of one recording store, split into properties and temporal data."""

    def __init__(self, path: Path, recording_id: str | None) -> None:
        RrdReader = _rrd_reader()

        self.path = path
        self.truncated = False
        self.cut_at: int | None = None
        try:
            self._read(RrdReader, path, recording_id)
        except RecordingError:
            raise
        except RuntimeError as e:
            msg = str(e)
            if "Not an RRD file" in msg or "too small" in msg:
                raise RecordingError(f"{path}: not a Rerun recording (.rrd)") from None
            data = path.read_bytes()
            cut = _scan_cut(data) if ("exceeds file size" in msg or "unexpected end" in msg.lower()) else None
            if not cut:
                raise RecordingError(f"{path}: corrupt recording: {msg.splitlines()[0][:160]}") from None
            with tempfile.TemporaryDirectory() as tmp:
                part = Path(tmp) / "prefix.rrd"
                part.write_bytes(data[:cut])
                try:
                    self._read(RrdReader, part, recording_id, cut=True)
                except RuntimeError as e2:
                    raise RecordingError(f"{path}: corrupt recording: {str(e2).splitlines()[0][:160]}") from None
            self.truncated = True
            self.cut_at = cut

    def _read(self, RrdReader, path: Path, recording_id: str | None, cut: bool = False) -> None:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            reader = RrdReader(path)
            stores = reader.recordings()
            if not stores and cut:  # the file ends within the blueprint at its head
                raise RecordingError(
                    f"{self.path}: recording cut short (no footer) before its first frame: nothing to replay"
                )
            if not stores:
                raise RecordingError(f"{self.path}: holds no recording")
            if recording_id is not None:
                chosen = [s for s in stores if s.recording_id == recording_id]
                if not chosen:
                    raise RecordingError(f"{self.path}: no recording with id {recording_id}")
                store = chosen[0]
            else:
                store = stores[-1]
            self.application_id = store.application_id
            self.recording_id = store.recording_id
            self.n_recordings = len(stores)
            if not (self.application_id == APPLICATION_ID or self.application_id.startswith(APPLICATION_ID + "-")):
                raise RecordingError(
                    f"{self.path}: a recording of the application '{self.application_id}', not of rollobs"
                )
            self.static: dict[str, list] = {}
            self.temporal: dict[str, list] = {}
            self.timelines: set[str] = set()
            for ch in reader.stream(store=store):
                target = self.static if ch.is_static else self.temporal
                target.setdefault(ch.entity_path.lstrip("/"), []).append(ch.to_record_batch())
                if not ch.is_static:
                    self.timelines.update(ch.timeline_names)
        if any("no footer" in str(w.message) for w in caught):
            self.truncated = True

    def prop(self, name: str) -> dict | None:
        """The last value of each component of property ``name`` (static: last wins)."""
        batches = self.static.get(f"__properties/{name}")
        if not batches:
            return None
        out: dict = {}
        for rb in batches:
            for col in rb.schema.names:
                if col.startswith("rerun.") or col in ("log_time", "log_tick"):
                    continue
                try:
                    values = rb.column(col).to_pylist()
                except ValueError as e:  # Arrow's own decoding (a string column that is not UTF-8)
                    raise RecordingError(f"{self.path}: the {name} property is unreadable: {_first_line(e)}") from None
                v = values[-1] if values else None
                if v is not None:
                    out[col] = v[0] if isinstance(v, list) and len(v) == 1 else v
        return out


def _text(value: Any) -> str:
    """A text property's value (the scenario TOML, a JSON document): a string, or bytes
    (a binary column) that are UTF-8. ValueError or TypeError otherwise."""
    if isinstance(value, (bytes, bytearray)):
        try:
            return bytes(value).decode("utf-8")
        except UnicodeDecodeError as e:
            raise ValueError(f"not UTF-8 text (invalid byte at offset {e.start})") from None
    if not isinstance(value, str):
        raise TypeError(f"not text but {type(value).__name__}")
    return value


def _event(e: Any) -> Event:
    """One entry of the ``events`` property: {t, step, key, value}."""
    if not isinstance(e, dict):
        raise TypeError(f"an event is {type(e).__name__}, not a JSON object")
    if not isinstance(e["key"], str):
        raise TypeError(f"the key of an event is not text: {e['key']!r}")
    return Event(t=float(e["t"]), step=int(e["step"]), key=e["key"], value=e["value"])


def _info(chunks: _Chunks) -> RecordingInfo:
    """The recording's properties, checked: every failure is one ``RecordingError`` line
    (also a property that is not UTF-8 text, not valid JSON, or of the wrong shape)."""
    path = chunks.path
    meta = chunks.prop("rollobs")
    if meta is None or "schema" not in meta:
        raise RecordingError(f"{path}: not a rollobs recording (no rollobs properties)")
    raw = meta["schema"]
    try:
        schema = int(raw)
        integral = not isinstance(raw, bool) and float(raw) == schema
    except (TypeError, ValueError, OverflowError):
        integral = False
    if not integral:
        raise RecordingError(f"{path}: recording schema {raw!r} is not a version number")
    if schema > SCHEMA_VERSION:
        raise RecordingError(
            f"{path}: written by a newer rollobs (recording schema {schema}); "
            f"this one reads schemas up to {SCHEMA_VERSION}"
        )
    if schema not in _READERS:
        raise RecordingError(
            f"{path}: unknown recording schema {schema} (this rollobs reads schemas "
            f"{', '.join(map(str, sorted(_READERS)))})"
        )
    sc = chunks.prop("scenario")
    if sc is None or "toml" not in sc:
        raise RecordingError(f"{path}: the recording has no scenario property")

    def js(name: str):
        p = chunks.prop(name)
        return None if p is None else json.loads(_text(p["json"]))

    name = "scenario"
    try:
        toml = _text(sc["toml"])
        scenario = loads(toml, source=f"{path} (stored scenario)")
        if "ramp" not in tomllib.loads(toml).get("steering", {}):  # written before steering edits ramped
            scenario = scenario.edit("steering.ramp", 0.0)
        name = "events"
        stored = js(name)
        if stored is not None and not isinstance(stored, list):
            raise TypeError(f"not a JSON list but {type(stored).__name__}")
        events = [_event(e) for e in stored or []]
        name = "rollobs"
        seed = int(meta.get("seed", 0))
        for key in ("dt", "record_rate"):  # numbers the reader and ``replay`` use
            float(meta.get(key) or 0.0)
        name = "summary"
        summary = js(name)
        name = "end"
        end = js(name)
        if end is not None and not isinstance(end, dict):
            raise TypeError(f"not a JSON object but {type(end).__name__}")
    except ScenarioError as e:  # the stored TOML is text but not a valid scenario (one line already)
        raise RecordingError(str(e)) from None
    except RecursionError:  # JSON (or TOML) nested deeper than the parser goes
        raise RecordingError(f"{path}: the {name} property is unreadable: nested too deeply") from None
    except (KeyError, TypeError, ValueError, OverflowError) as e:  # JSONDecodeError is a ValueError
        why = f"no key {e}" if isinstance(e, KeyError) else _first_line(e)
        raise RecordingError(f"{path}: the {name} property is unreadable: {why}") from None
    return RecordingInfo(
        path=path,
        application_id=chunks.application_id,
        recording_id=chunks.recording_id,
        schema=schema,
        version=str(meta.get("version", "?")),
        seed=seed,
        scenario=scenario,
        toml=toml,
        events=events,
        summary=summary,
        end=end,
        truncated=chunks.truncated or end is None,
        properties=meta,
        truth=bool(meta.get("truth", True)),
    )


def _open(path: str | Path, recording_id: str | None) -> _Chunks:
    path = Path(path)
    if not path.is_file():
        raise RecordingError(f"{path}: no such file")
    return _Chunks(path, recording_id)


def info(path: str | Path, *, recording_id: str | None = None) -> RecordingInfo:
    """The recording's properties (scenario, events, versions, summary)."""
    return _info(_open(path, recording_id))


def recordings(path: str | Path) -> list[str]:
    """The recording ids in a file (``read`` takes the last one unless told)."""
    RrdReader = _rrd_reader()

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            return [s.recording_id for s in RrdReader(Path(path)).recordings()]
        except RuntimeError as e:
            raise RecordingError(f"{path}: {str(e).splitlines()[0][:160]}") from None


def _stack_scalars(chunks: _Chunks, entity: str, k: int) -> tuple[np.ndarray, np.ndarray]:
    t_parts, v_parts = [], []
    for rb in chunks.temporal.get(entity, []):
        if TIMELINE not in rb.schema.names or "Scalars:scalars" not in rb.schema.names:
            continue
        col = rb.column("Scalars:scalars")
        vals = col.flatten().to_numpy(zero_copy_only=False).reshape(-1, k)
        t_parts.append(rb.column(TIMELINE).cast("int64").to_numpy(zero_copy_only=False))
        v_parts.append(vals)
    if not t_parts:
        return np.zeros(0, dtype=np.int64), np.zeros((0, k))
    t, v = np.concatenate(t_parts), np.concatenate(v_parts)
    order = np.argsort(t, kind="stable")
    return t[order], v[order]


def _stack_profiles(chunks: _Chunks, entity: str, n_xi: int) -> tuple[np.ndarray, np.ndarray]:
    t_parts, v_parts = [], []
    for rb in chunks.temporal.get(entity, []):
        if TIMELINE not in rb.schema.names or "LineStrips2D:strips" not in rb.schema.names:
            continue
        flat = rb.column("LineStrips2D:strips").flatten().flatten().flatten().to_numpy(zero_copy_only=False)
        if flat.size != rb.num_rows * n_xi * 2:
            raise RecordingError(
                f"{chunks.path}: {entity} has strips of {flat.size // max(2 * rb.num_rows, 1)} "
                f"points, the ξ grid {n_xi}"
            )
        v_parts.append(flat.reshape(-1, n_xi, 2)[..., 1])
        t_parts.append(rb.column(TIMELINE).cast("int64").to_numpy(zero_copy_only=False))
    if not t_parts:
        return np.zeros(0, dtype=np.int64), np.zeros((0, n_xi))
    t, v = np.concatenate(t_parts), np.concatenate(v_parts)
    order = np.argsort(t, kind="stable")
    return t[order], v[order]


def read(path: str | Path, *, recording_id: str | None = None) -> Trajectory:
    """The recording as the Trajectory a live run produces, at the recording rate:
    ``.t``, ``.data`` (X, X_hat, U, theta, theta_hat, phi_f, K1z, K1z_hat, Y1, Y2, pose,
    the five scalar series, z and z_hat as (n, 2, n_xi) float32-exact), ``.xi``,
    ``.events``, ``.scenario`` and ``.status`` ("finished", "diverged",
    "interrupted", or "truncated" for a file cut short, with a ``RecordingTruncated``
    warning). With several recordings in one file, the last unless ``recording_id``
    names one. Raises ``RecordingError`` (one line) for a file it cannot use."""
    return load_recording(path, recording_id=recording_id, _stacklevel=3)[0]


def load_recording(
    path: str | Path, *, recording_id: str | None = None, _stacklevel: int = 2
) -> tuple[Trajectory, RecordingInfo]:
    """``read`` and ``info`` in one pass over the file: (Trajectory, RecordingInfo)."""
    chunks = _open(path, recording_id)
    rec = _info(chunks)
    path = chunks.path
    if TIMELINE not in chunks.timelines:
        if chunks.truncated and rec.end is None:  # a rollobs file whose writer died before the first batch
            raise RecordingError(f"{path}: recording cut short (no footer) before its first frame: nothing to replay")
        raise RecordingError(f"{path}: the recording has no {TIMELINE} timeline")
    traj = _READERS[rec.schema](chunks, rec)  # _info checked that a reader exists
    if rec.truncated:
        t_end = float(traj.t[-1]) if len(traj.t) else 0.0
        traj.status = "truncated"
        traj.message = f"recording cut short (no footer): read up to t = {t_end:.4g} s"
        warnings.warn(f"{path}: {traj.message}", RecordingTruncated, stacklevel=_stacklevel)
    return traj, rec


def _read_v1(chunks: _Chunks, rec: RecordingInfo) -> Trajectory:
    path = chunks.path
    prof = chunks.prop("profiles")
    truth = rec.truth  # false: a run on a measured log, whose Trajectory has none of PLANT_ONLY's keys
    model = rec.scenario.model.model
    entities, strip_entities = scalars(model, truth), profiles(model, truth)
    per_entity = {e: _stack_scalars(chunks, e, len(cols)) for e, cols in entities.items()}
    # the observer variants' series, where the file has them (a file before them has none)
    variants = {e: spec for e, spec in variant_entities(rec.scenario, truth).items() if chunks.temporal.get(e)}
    if variants and len(variants) == len(variant_entities(rec.scenario, truth)):
        per_entity.update({e: _stack_scalars(chunks, e, 1) for e in variants})
    else:
        variants = {}
    if all(len(t) == 0 for t, _ in per_entity.values()):
        raise RecordingError(f"{path}: the recording has no frames on {TIMELINE}")
    # frames present in every entity (a file cut short may end with some entities ahead)
    common = None
    for t, _ in per_entity.values():
        common = t if common is None else np.intersect1d(common, t)
    if prof is not None and "xi" in prof:
        try:
            xi = np.asarray(prof["xi"], dtype=float)
        except (TypeError, ValueError) as e:
            raise RecordingError(f"{path}: the profiles property is unreadable: {_first_line(e)}") from None
        if xi.ndim != 1 or len(xi) == 0:
            raise RecordingError(f"{path}: the profiles property is unreadable: the ξ grid has shape {xi.shape}")
    else:  # no grid property: the scenario's output grid, as Scenario.problem() makes it
        xi = np.linspace(0.0, 1.0, rec.scenario.run.profile_points)
    try:  # the strips' deflection is drawn ×z_scale per patch (``Patch.z_scale``); a file without it: at 1
        z_scale = np.broadcast_to(np.asarray((prof or {}).get("z_scale", 1.0), dtype=float), (len(model.patches),))
    except (TypeError, ValueError) as e:
        raise RecordingError(f"{path}: the profiles property is unreadable: z_scale: {_first_line(e)}") from None
    if not np.all(np.isfinite(z_scale) & (z_scale > 0)):
        raise RecordingError(f"{path}: the profiles property is unreadable: z_scale = {z_scale.tolist()}")
    strips = {}
    if any(chunks.temporal.get(e) for e in strip_entities):
        for entity in strip_entities:
            t, v = _stack_profiles(chunks, entity, len(xi))
            strips[entity] = (t, v)
            common = np.intersect1d(common, t)
    if len(common) == 0:
        raise RecordingError(f"{path}: the recording has no complete frame")

    def pick(t: np.ndarray, v: np.ndarray) -> np.ndarray:
        idx = np.searchsorted(t, common)
        return v[idx]

    cols: dict[str, dict[int | None, np.ndarray]] = {}
    for entity, spec in entities.items():
        values = pick(*per_entity[entity])
        for j, (key, c, _) in enumerate(spec):
            cols.setdefault(key, {})[c] = values[:, j]
    data: dict[str, np.ndarray] = {}
    for key, by_col in cols.items():
        if None in by_col:
            data[key] = by_col[None]
        else:
            data[key] = np.stack([by_col[c] for c in sorted(by_col)], axis=-1)
    for key in ("z", "z_hat") if strips else ():
        parts = [pick(*strips[e]) for e, (k, _) in strip_entities.items() if k == key]
        if parts:
            data[key] = -np.stack(parts, axis=1).astype(float) / (1000.0 * z_scale[:, None])
    end = rec.end or {}
    t = common.astype(float) * 1e-9
    dt = float(rec.properties.get("dt", 0.0) or 0.0)
    if dt > 0:  # frames lie on the step grid: t = n·dt exactly as the live run computes it
        n = np.round(t / dt)
        if np.all(np.abs(n * dt - t) < 1e-7):
            t = n * dt
    if truth:  # the exact steering rates, as the run's export has them
        data["U_rate"] = steering_rates(rec.scenario, rec.events, t)
    traj = Trajectory(
        t=t,
        data=data,
        xi=xi,
        names=model.series,
        events=list(rec.events),
        scenario=rec.scenario,
        status=end.get("status", "finished"),
        message=(rec.summary.get("message", "") if isinstance(rec.summary, dict) else str(end.get("message", ""))),
    )
    for v, vs in rec.scenario.variants() if variants else ():
        theta = [pick(*per_entity[f"theta/{p.name}/{v.slug}"])[:, 0] for p in model.patches]
        data = dict(theta_hat=np.stack(theta, axis=-1))
        if f"norms/{v.slug}" in variants:  # ‖(X̃, z̃)‖ with a plant only
            data["norm_err"] = pick(*per_entity[f"norms/{v.slug}"])[:, 0]
        traj.variants[v.name] = Trajectory(t=t, data=data, xi=xi, names=model.series, scenario=vs, status=traj.status)
    return traj


_READERS = {1: _read_v1}  # schema version → reader; older schemas keep their reader here


def resimulate(path: str | Path, *, recording_id: str | None = None, progress=None, sinks=()) -> Trajectory:
    """Run the stored scenario again with the stored parameter changes, at the output
    rate of a live run; deterministic, so it reproduces the recorded numbers. A recording
    without truth (a run on a measured log) is a ``RecordingError``: it has no plant."""
    rec = info(path, recording_id=recording_id)
    rec.require_plant()
    return simulate_scenario(rec.scenario, events=rec.events, progress=progress, sinks=sinks)
