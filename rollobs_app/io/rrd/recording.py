"""Rerun recordings of a run (.rrd): the writer (a sink), the blueprint, the reader.

This is the only module of the package that imports rerun (rerun-sdk 0.41). The
recording is self-describing: the scenario TOML text, the timed parameter changes,
the seed and the versions are recording properties, so a file re-simulates to the
same numbers (``resimulate``) and reads back into the Trajectory a live run produces
(``read``).

Layout, recording-schema version 1 (``SCHEMA_VERSION``)
--------------------------------------------------------
Timeline ``sim_time``: a duration, the simulated time, one frame every
``RrdWriter.every`` steps (the scenario's ``run.record_rate``, 100 Hz by default).
Every entity below has one row per frame. Scalars are float64, so series read back
exactly; the profiles are float32 line strips.

    theta/front, theta/rear        [θ_i, θ̂_i]                      Scalars
    states/v_y, states/r           [v_y, v̂_y], [r, r̂]
    norms                          [‖(X,z)‖, ‖(X̂,ẑ)‖, ‖(X̃,z̃)‖]
    pe/pe_level, pe/lyapunov_V     [pe_level], [V]
    measurements/Y1, /Y2           [Y_k front, Y_k rear]
    steering                       [δ1, δ2]
    forces/front, forces/rear      [F_yi, F̂_yi]
    estimator/phi_f                [phi_f_1, phi_f_2]
    vehicle/pose                   [heading ψ, x, y]
    profiles/{front,rear}/{z,z_hat}  LineStrips2D, one strip of points
                                   (ξ L_i [mm], −z_i(ξ) [mm]): the contact patch at
                                   scale 1:1, deflection drawn upward (Rerun's 2D
                                   views point y down, hence the sign)
    events                         TextLog "key = value" at the time of each change

Series names, colours and strip colours are static. Properties (static, under
``/__properties``): ``rollobs`` (schema, package version, application, seed, dt,
steps per frame, record rate, the ξ grid), ``scenario`` (TOML text), ``events`` (JSON
list of {t, step, key, value}, re-sent at every change so a file cut short still has
them), and at ``close``: ``summary`` (JSON of ``metrics.summary``, or null) and
``end`` (JSON {status, t_end, frames}). A recording stopped early by a full disk has
no summary and ``end`` = {status: "stopped", t_end, frames, message}.

Reading
-------
``read`` raises ``RecordingError`` (str() is one line) for: a missing file, a file that
is not a Rerun recording, corrupt chunks, another application's recording, a
recording without ``sim_time``, a newer schema. A file without footer (the writing
process was killed, or the file was cut) is read as far as it goes: the Trajectory's
``status`` is ``"truncated"``, its ``message`` says up to which time, and a
``RecordingTruncated`` warning (``warnings`` module) says the same.
"""

from __future__ import annotations

import json
import os
import struct
import tempfile
import threading
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ... import __version__
from ...core.outputs import Trajectory
from ...core.problem import Event
from ...errors import RecordingError, ScenarioError
from ...scenario import check_events, loads, simulate_scenario
from ...vehicle.columns import SERIES, entities

SCHEMA_VERSION = 1
APPLICATION_ID = "rollobs"
TIMELINE = "sim_time"

_TRUE = [(31, 119, 180), (44, 160, 44)]  # profiles per axle: truth
_EST = [(255, 127, 14), (214, 39, 40)]  # its estimate

# entity → [(data key, column or None, series name)], in the frame's column order,
# and the series colours: from the one column schema (``vehicle.columns``)
SCALARS: dict[str, list[tuple[str, int | None, str]]] = {
    entity: [(c.key, c.index, c.title) for c in cols] for entity, cols in entities().items()}
_COLORS = {entity: [c.color for c in cols] for entity, cols in entities().items()
           if all(c.color is not None for c in cols)}
# profile entity → (data key, axle)
PROFILES = {
    "profiles/front/z": ("z", 0), "profiles/front/z_hat": ("z_hat", 0),
    "profiles/rear/z": ("z", 1), "profiles/rear/z_hat": ("z_hat", 1),
}
_PROFILE_STYLE = {"z": ("z (true)", _TRUE[0]), "z_hat": ("ẑ (estimate)", _EST[0])}


class RecordingTruncated(UserWarning):
    """A recording without footer, read as far as it goes."""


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


def blueprint():
    """The default layout stored in every file, so ``rerun out.rrd`` opens readable."""
    _rr()
    import rerun.blueprint as rrb

    ts = rrb.TimeSeriesView
    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(
                ts(origin="/theta", name="θ̂ against θ (per axle)"),
                ts(origin="/states", name="states against estimates"),
                ts(origin="/norms", name="error norms"),
            ),
            rrb.Horizontal(
                rrb.Vertical(ts(origin="/pe/pe_level", name="PE level"),
                             ts(origin="/pe/lyapunov_V", name="Lyapunov V")),
                rrb.Tabs(
                    ts(origin="/measurements", name="measurements Y1, Y2"),
                    ts(origin="/steering", name="steering"),
                    ts(origin="/forces", name="tyre forces"),
                    rrb.TextLogView(origin="/events", name="parameter changes"),
                ),
            ),
            rrb.Horizontal(
                rrb.Spatial2DView(origin="/profiles/front", name="front patch: z₁, ẑ₁ [mm] over ξ·L₁ [mm]",
                                  visual_bounds=rrb.VisualBounds2D(x_range=[-5.0, 115.0], y_range=[-20.0, 20.0])),
                rrb.Spatial2DView(origin="/profiles/rear", name="rear patch: z₂, ẑ₂ [mm] over ξ·L₂ [mm]",
                                  visual_bounds=rrb.VisualBounds2D(x_range=[-5.0, 95.0], y_range=[-12.0, 12.0])),
            ),
        ),
        collapse_panels=True,
    )


def _jsonable(x: Any) -> Any:
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, (tuple, list)):
        return [_jsonable(v) for v in x]
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    return x


def _first_line(e: BaseException) -> str:
    return (str(e).splitlines() or [type(e).__name__])[0][:200]


def _check_writable(path: Path) -> None:
    """Rerun's file sink reports errors on its own thread; find them up front."""
    if path.is_dir():
        raise RecordingError(f"{path}: is a directory")
    if path.exists() and not path.is_file():
        raise RecordingError(f"{path}: not a regular file")
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise RecordingError(f"{path}: cannot write: directory {parent} does not exist")
    try:
        with open(path, "ab"):
            pass
    except OSError as e:
        raise RecordingError(f"{path}: cannot write: {e.strerror}") from None
    free = _free_bytes(parent)
    if free is not None and free < MIN_FREE:
        raise RecordingError(f"{path}: cannot write: only {free / 1e3:.0f} kB free on {parent} "
                             f"(a recording needs at least {MIN_FREE / 1e3:.0f} kB)")


MIN_FREE = 256_000  # [bytes] free space needed to start a recording
_MARGIN = 64_000  # [bytes] kept free beyond the next batch and the footer


def _free_bytes(directory: Path) -> int | None:
    """Free space for this process on the file system of ``directory`` (None if unknown)."""
    try:
        st = os.statvfs(directory)
    except (OSError, AttributeError):
        return None
    return st.f_bavail * st.f_frsize


class RrdWriter:
    """A sink that records a run to ``path`` (an .rrd file), with the blueprint.

    ``every`` = round(1 / (record_rate · dt)) steps between frames. ``handle(sample)``
    takes one ``Simulation.sample()`` (batch B = 1) and records it as one frame at
    sim_time = its t; ``event(ev)`` records a parameter change (an ``Event``) and keeps
    it for the properties; ``close(summary)`` writes the final properties and
    finalises the file (flush + disconnect) so that ``rerun rrd verify`` passes.
    Use it as a context manager: leaving the block, also by an exception (Ctrl-C),
    closes the file, with status "interrupted" after an exception.

    Frames are buffered and sent in columns every ``batch_frames`` frames (cheaper
    than one log call per series and frame), or once the oldest buffered frame is
    ``batch_seconds`` of wall time old (if given), whichever comes first; ``send()``
    sends the buffer at once (a paused run), ``close`` sends the rest. A process killed
    before ``close`` loses at most those frames and Rerun's own 200 ms batch. Rerun
    keeps an entry per chunk in memory until the file is finalised, so a long live
    recording wants large batches, and a wall-time cap bounds what a kill loses.
    Each writer is one recording with its own ``recording_id`` (a fresh UUID unless
    given): start a new writer on a reset or a scenario switch, so ``sim_time`` never
    goes backwards within a recording. ``handle`` and ``event`` may be called from
    different threads (explicit times, and a lock).

    Write failures never reach the simulation. Rerun's file sink writes on its own
    thread and reports errors there, so the writer checks the free space of the file
    system before each batch: when the next batch, the footer and a margin no longer
    fit, it stops recording cleanly (the file keeps its footer and passes ``rerun rrd
    verify``, status "stopped"). A failure it learns of later (Rerun's flush fails) ends
    the recording too. Either way ``failure`` holds the one-line message, later frames
    are dropped silently (``dropped`` counts them) and ``close`` raises
    ``RecordingError`` with that message.
    """

    def __init__(self, path: str | Path, scenario, *, recording_id: str | None = None,
                 application_id: str = APPLICATION_ID, batch_frames: int = 50,
                 batch_seconds: float | None = None) -> None:
        rr = _rr()
        self.path = Path(path)
        self.scenario = scenario
        dt = scenario.numerics.dt
        self.every = max(1, round(1.0 / (scenario.run.record_rate * dt)))
        self.events: list[Event] = []
        self.batch_frames = max(1, int(batch_frames))
        self.batch_seconds = batch_seconds
        self._first_at = 0.0  # wall time (monotonic) of the oldest buffered frame
        self.frames = 0
        self.t_last: float | None = None
        self.closed = False
        self.failure: str | None = None  # why the recording stopped early (a write failure)
        self.dropped = 0  # frames not recorded after a failure
        self._sent = 0  # frames handed to Rerun
        self._t_sent: float | None = None  # time of the last of them
        self._chunks = 0  # chunks handed to Rerun (the footer's manifest grows with them)
        self._status = "finished"
        self._lock = threading.RLock()
        self._frames: list[tuple[float, dict]] = []  # (t, the sample) to send
        self._dir = self.path.parent if str(self.path.parent) else Path(".")
        n_scalars = sum(len(cols) for cols in SCALARS.values())
        # bytes one frame takes in the file, generously (float64 scalars, float32 strips)
        self._frame_bytes = int(1.5 * (8 * n_scalars + 4 * 8 * scenario.run.profile_points)) + 64
        _check_writable(self.path)
        self.rec = rr.RecordingStream(application_id, recording_id=recording_id)
        self.recording_id = self.rec.get_recording_id()
        try:
            self.rec.save(self.path, default_blueprint=blueprint())
        except RuntimeError as e:
            self.closed = True
            raise RecordingError(f"{self.path}: cannot write: {_first_line(e)}") from None
        self.rec.send_recording_name(f"{scenario.meta.name}")
        self.rec.send_property("rollobs", rr.AnyValues(
            schema=SCHEMA_VERSION, version=__version__, application=application_id, seed=scenario.run.seed,
            dt=dt, steps_per_frame=self.every, record_rate=1.0 / (self.every * dt), timeline=TIMELINE))
        self.rec.send_property("scenario", rr.AnyValues(toml=scenario.dumps()))
        # the output grid of the profiles, as Scenario.problem() makes it
        self._xi = np.linspace(0.0, 1.0, scenario.run.profile_points)
        L = np.asarray(scenario.vehicle.L, dtype=float)
        self._x_mm = (1000.0 * L[:, None] * self._xi).astype(np.float32)
        self.rec.send_property("profiles", rr.AnyValues(xi=self._xi, L=L))
        self._send_events()
        for entity, cols in SCALARS.items():
            style = dict(names=[name for _, _, name in cols])
            if entity in _COLORS:
                style["colors"] = _COLORS[entity]
            self.rec.log(entity, rr.SeriesLines(**style), static=True)
        for entity, (key, axle) in PROFILES.items():
            label, color = _PROFILE_STYLE[key]
            self.rec.log(entity, rr.LineStrips2D.from_fields(colors=[color], labels=[label], radii=[0.25],
                                                             show_labels=False), static=True)
        # static logs go through Rerun's batcher, columns do not: flush so the properties
        # are at the head of the file, and a file cut short still carries them
        try:
            self.rec.flush()
        except RuntimeError as e:
            self.closed = True
            self.rec.disconnect()
            raise RecordingError(f"{self.path}: cannot write: {_first_line(e)}") from None

    # --- sink interface ------------------------------------------------------------
    def handle(self, sample: dict[str, np.ndarray]) -> None:
        """Record one frame from a ``Simulation.sample()`` (leading batch axis, B = 1).
        The sample is kept as it is (its arrays are never changed later) and turned into
        columns a batch at a time, in ``_send_frames``."""
        if sample["z"].shape[-1] != len(self._xi):  # run.profile_points changed mid-run: keep the recorded grid
            old = np.linspace(0.0, 1.0, sample["z"].shape[-1])
            sample = dict(sample, **{k: np.apply_along_axis(lambda f: np.interp(self._xi, old, f), -1, sample[k])
                                     for k in ("z", "z_hat")})
        t = float(sample["t"][0])
        with self._lock:
            if self.failure is not None:  # stopped by a write failure: the run goes on
                self.dropped += 1
                return
            if self.closed:
                raise RecordingError(f"{self.path}: the recording is closed")
            now = time.monotonic()
            if not self._frames:
                self._first_at = now
            self._frames.append((t, sample))  # one append: a Ctrl-C cannot leave half a frame
            self.frames += 1
            self.t_last = t
            if len(self._frames) >= self.batch_frames or (
                    self.batch_seconds is not None and now - self._first_at >= self.batch_seconds):
                self._send_frames()

    def send(self) -> None:
        """Send the buffered frames now (a paused run: nothing waits in memory)."""
        with self._lock:  # after a failure the buffer stays empty; an empty one sends nothing
            if not self.closed:
                self._send_frames()

    def event(self, ev: Event) -> None:
        """Record a parameter change at its time and keep it in the ``events`` property."""
        rr = _rr()
        with self._lock:
            if self.closed and self.failure is None:
                raise RecordingError(f"{self.path}: the recording is closed")
            self.events.append(ev)
            if self.failure is not None:
                return
            text = f"{ev.key} = {json.dumps(_jsonable(ev.value), ensure_ascii=False)}"
            self.rec.send_columns("events", indexes=[rr.TimeColumn(TIMELINE, duration=[float(ev.t)])],
                                  columns=rr.TextLog.columns(text=[text], level=["INFO"]))
            self._chunks += 1
            self._send_events()
            try:
                self.rec.flush()  # the change reaches the file before later frames
            except RuntimeError as e:
                self._stop(f"cannot write: {_first_line(e)}", clean=False)

    def close(self, summary: dict | None = None) -> None:
        """Send the buffered frames and the final properties, then finalise the file.
        Calling it again does nothing. Raises ``RecordingError`` if the recording
        stopped early (``failure``) or the file did not come out complete."""
        rr = _rr()
        with self._lock:
            if self.closed:
                return
            self.closed = True
            if self.failure is None:
                try:
                    self._send_frames()
                    if self.failure is None:
                        self._send_events()
                        self.rec.send_property("summary", rr.AnyValues(json=json.dumps(_jsonable(summary))))
                        status = self._status
                        if status == "finished" and isinstance(summary, dict) and summary.get("status"):
                            status = summary["status"]
                        end = dict(status=status, t_end=self.t_last, frames=self.frames)
                        self.rec.send_property("end", rr.AnyValues(json=json.dumps(end)))
                        self.rec.flush()
                except RuntimeError as e:  # Rerun's file writer has stopped (disk full, I/O error)
                    self._stop(f"cannot write: {_first_line(e)}", clean=False)
                finally:
                    self.rec.disconnect()
            if self.failure is not None:
                raise RecordingError(self.failure)
        self._verify()

    def _stop(self, reason: str, *, clean: bool) -> None:
        """End the recording early on a write failure; the run goes on unrecorded.
        ``clean``: there is room left to finalise the file (footer, "stopped" status)."""
        self.dropped += len(self._frames)
        self._frames = []
        t = self._t_sent if self._t_sent is not None else 0.0
        if clean:
            try:
                end = dict(status="stopped", t_end=self._t_sent, frames=self._sent, message=reason)
                self.rec.send_property("end", _rr().AnyValues(json=json.dumps(end)))
                self.rec.flush()
            except RuntimeError:
                clean = False
        self.rec.disconnect()
        free = _free_bytes(self._dir)
        where = f"{free / 1e3:.0f} kB free on {self._dir}" if free is not None else f"free space on {self._dir} unknown"
        if clean:
            self.failure = (f"{self.path}: {reason}: recording stopped at t = {t:.4g} s, the file is complete up to "
                            f"there; the run went on unrecorded")
        else:
            self.failure = (f"{self.path}: {reason} ({where}): the file ends early without footer (replay reads "
                            f"it as far as it goes); the run went on unrecorded")

    def _verify(self) -> None:
        """Rerun's file sink reports write errors on its own thread, so look at the
        result: a finalised file has a footer with the manifest (a few ms to read)."""
        RrdReader = _rrd_reader()

        try:
            with warnings.catch_warnings():
                warnings.simplefilter("error")  # "no footer" is a failure here
                RrdReader(self.path).store()
        except Exception as e:  # noqa: BLE001 (any failure to read back is a write failure)
            raise RecordingError(f"{self.path}: the recording was not written completely: {_first_line(e)}") from None

    def __enter__(self) -> "RrdWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
            return
        self._status = "interrupted" if issubclass(exc_type, (KeyboardInterrupt, SystemExit)) else "failed"
        try:
            self.close()
        except RecordingError as e:  # the exception in flight goes on; the failure is kept here
            self.failure = self.failure or str(e)

    def set_status(self, status: str) -> None:
        """The run's status for the ``end`` property ("finished", "diverged", ...)."""
        self._status = status

    # --- internals -------------------------------------------------------------------
    def _send_events(self) -> None:
        evs = [dict(t=float(e.t), step=int(e.step), key=e.key, value=_jsonable(e.value)) for e in self.events]
        self.rec.send_property("events", _rr().AnyValues(json=json.dumps(evs)))

    def _send_frames(self) -> None:
        """Send the buffered frames. The buffer is emptied only once all is sent: a send
        interrupted (Ctrl-C) is sent again in full by ``close`` (the reader takes the
        first of a repeated frame; they are equal)."""
        if not self._frames:
            return
        rr = _rr()
        n = len(self._frames)
        free = _free_bytes(self._dir)
        # this batch, the frames and properties that may follow before close, the footer
        # (its manifest: a few hundred bytes per chunk) and a margin
        need = self._frame_bytes * (n + self.batch_frames) + 400 * (self._chunks + 2 * len(SCALARS)) + _MARGIN
        if free is not None and free < need:
            self._stop(f"disk nearly full ({free / 1e3:.0f} kB free on {self._dir})", clean=True)
            return
        times = [f[0] for f in self._frames]
        index = [rr.TimeColumn(TIMELINE, duration=np.array(times))]
        stacked: dict[str, np.ndarray] = {}

        def series(key: str) -> np.ndarray:  # (n, ...) over the batch's frames
            if key not in stacked:
                stacked[key] = np.stack([f[1][key][0] for f in self._frames]).astype(float, copy=False)
            return stacked[key]

        A = np.column_stack([series(k) if c is None else series(k)[:, c]
                             for cols in SCALARS.values() for k, c, _ in cols])
        j = 0
        for entity, cols in SCALARS.items():
            k = len(cols)
            self.rec.send_columns(entity, indexes=index,
                                  columns=rr.Scalars.columns(scalars=A[:, j:j + k]).partition([k] * n))
            j += k
        Z = np.stack([series("z"), series("z_hat")], axis=1)  # (n, 2 kinds, 2 axles, n_xi)
        kinds = {"z": 0, "z_hat": 1}
        for entity, (key, axle) in PROFILES.items():
            with np.errstate(over="ignore", invalid="ignore"):  # a diverging run: inf is the honest value
                y = (-1000.0 * Z[:, kinds[key], axle]).astype(np.float32)
            pts = np.stack([np.broadcast_to(self._x_mm[axle], y.shape), y], axis=-1)  # (n, n_xi, 2)
            self.rec.send_columns(entity, indexes=index, columns=rr.LineStrips2D.columns(strips=np.ascontiguousarray(pts)))
        self._frames = []
        self._sent += n
        self._t_sent = times[-1]
        self._chunks += len(SCALARS) + len(PROFILES)


# --- reading -----------------------------------------------------------------------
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
                raise RecordingError(f"{self.path}: recording cut short (no footer) before its first frame: "
                                     "nothing to replay")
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
                raise RecordingError(f"{self.path}: a recording of the application '{self.application_id}', "
                                     f"not of rollobs")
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
                v = rb.column(col).to_pylist()[-1]
                if v is not None:
                    out[col] = v[0] if isinstance(v, list) and len(v) == 1 else v
        return out


def _info(chunks: _Chunks) -> RecordingInfo:
    path = chunks.path
    meta = chunks.prop("rollobs")
    if meta is None or "schema" not in meta:
        raise RecordingError(f"{path}: not a rollobs recording (no rollobs properties)")
    raw = meta["schema"]
    try:
        schema = int(raw)
        integral = not isinstance(raw, bool) and float(raw) == schema
    except (TypeError, ValueError):
        integral = False
    if not integral:
        raise RecordingError(f"{path}: recording schema {raw!r} is not a version number")
    if schema > SCHEMA_VERSION:
        raise RecordingError(f"{path}: written by a newer rollobs (recording schema {schema}); "
                             f"this one reads schemas up to {SCHEMA_VERSION}")
    if schema not in _READERS:
        raise RecordingError(f"{path}: unknown recording schema {schema} (this rollobs reads schemas "
                             f"{', '.join(map(str, sorted(_READERS)))})")
    sc = chunks.prop("scenario")
    if sc is None or "toml" not in sc:
        raise RecordingError(f"{path}: the recording has no scenario property")
    try:
        scenario = loads(sc["toml"], source=f"{path} (stored scenario)")
    except ScenarioError as e:
        raise RecordingError(str(e)) from None

    def js(name: str):
        p = chunks.prop(name)
        return None if p is None else json.loads(p["json"])

    name = "events"
    try:
        events = [Event(t=float(e["t"]), step=int(e["step"]), key=e["key"], value=e["value"])
                  for e in js(name) or []]
        name = "rollobs"
        seed = int(meta.get("seed", 0))
        name = "summary"
        summary = js(name)
        name = "end"
        end = js(name)
    except (KeyError, TypeError, ValueError) as e:  # JSONDecodeError is a ValueError
        why = f"no key {e}" if isinstance(e, KeyError) else _first_line(e)
        raise RecordingError(f"{path}: the {name} property is unreadable: {why}") from None
    return RecordingInfo(path=path, application_id=chunks.application_id, recording_id=chunks.recording_id,
                         schema=schema, version=str(meta.get("version", "?")), seed=seed,
                         scenario=scenario, toml=sc["toml"], events=events, summary=summary, end=end,
                         truncated=chunks.truncated or end is None, properties=meta)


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


def _stack_scalars(chunks: _Chunks, entity: str) -> tuple[np.ndarray, np.ndarray]:
    t_parts, v_parts = [], []
    for rb in chunks.temporal.get(entity, []):
        if TIMELINE not in rb.schema.names or "Scalars:scalars" not in rb.schema.names:
            continue
        col = rb.column("Scalars:scalars")
        k = len(SCALARS[entity])
        vals = col.flatten().to_numpy(zero_copy_only=False).reshape(-1, k)
        t_parts.append(rb.column(TIMELINE).cast("int64").to_numpy(zero_copy_only=False))
        v_parts.append(vals)
    if not t_parts:
        return np.zeros(0, dtype=np.int64), np.zeros((0, len(SCALARS[entity])))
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
            raise RecordingError(f"{chunks.path}: {entity} has strips of {flat.size // max(2 * rb.num_rows, 1)} "
                                 f"points, the ξ grid {n_xi}")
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


def load_recording(path: str | Path, *, recording_id: str | None = None,
                   _stacklevel: int = 2) -> tuple[Trajectory, RecordingInfo]:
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
    per_entity = {e: _stack_scalars(chunks, e) for e in SCALARS}
    if all(len(t) == 0 for t, _ in per_entity.values()):
        raise RecordingError(f"{path}: the recording has no frames on {TIMELINE}")
    # frames present in every entity (a file cut short may end with some entities ahead)
    common = None
    for t, _ in per_entity.values():
        common = t if common is None else np.intersect1d(common, t)
    if prof is not None and "xi" in prof:
        xi = np.asarray(prof["xi"], dtype=float)
    else:  # no grid property: the scenario's output grid, as Scenario.problem() makes it
        xi = np.linspace(0.0, 1.0, rec.scenario.run.profile_points)
    profiles = {}
    if any(chunks.temporal.get(e) for e in PROFILES):
        for entity in PROFILES:
            t, v = _stack_profiles(chunks, entity, len(xi))
            profiles[entity] = (t, v)
            common = np.intersect1d(common, t)
    if len(common) == 0:
        raise RecordingError(f"{path}: the recording has no complete frame")

    def pick(t: np.ndarray, v: np.ndarray) -> np.ndarray:
        idx = np.searchsorted(t, common)
        return v[idx]

    cols: dict[str, dict[int | None, np.ndarray]] = {}
    for entity, spec in SCALARS.items():
        values = pick(*per_entity[entity])
        for j, (key, c, _) in enumerate(spec):
            cols.setdefault(key, {})[c] = values[:, j]
    data: dict[str, np.ndarray] = {}
    for key, by_col in cols.items():
        if None in by_col:
            data[key] = by_col[None]
        else:
            data[key] = np.stack([by_col[c] for c in sorted(by_col)], axis=-1)
    if profiles:
        for key in ("z", "z_hat"):
            axles = [pick(*profiles[e]) for e, (k, _) in PROFILES.items() if k == key]
            data[key] = -np.stack(axles, axis=1).astype(float) / 1000.0
    end = rec.end or {}
    t = common.astype(float) * 1e-9
    dt = float(rec.properties.get("dt", 0.0) or 0.0)
    if dt > 0:  # frames lie on the step grid: t = n·dt exactly as the live run computes it
        n = np.round(t / dt)
        if np.all(np.abs(n * dt - t) < 1e-7):
            t = n * dt
    return Trajectory(t=t, data=data, xi=xi, names=dict(SERIES),
                      events=list(rec.events), scenario=rec.scenario, status=end.get("status", "finished"),
                      message=(rec.summary.get("message", "") if isinstance(rec.summary, dict)
                               else str(end.get("message", ""))))


_READERS = {1: _read_v1}  # schema version → reader; older schemas keep their reader here


def resimulate(path: str | Path, *, recording_id: str | None = None, progress=None, sinks=()) -> Trajectory:
    """Run the stored scenario again with the stored parameter changes, at the output
    rate of a live run; deterministic, so it reproduces the recorded numbers."""
    rec = info(path, recording_id=recording_id)
    return simulate_scenario(rec.scenario, events=rec.events, progress=progress, sinks=sinks)
