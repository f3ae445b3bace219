"""The writer of a recording (.rrd): ``RrdWriter``, a sink of the simulation, and its
checks of the target (writable, free space). The layout it writes is ``layout``'s."""

from __future__ import annotations

import json
import os
import threading
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from ... import __version__
from ...core.problem import Event
from ...errors import RecordingError
from ...models.base import LOG10, THICK
from .layout import (
    APPLICATION_ID,
    AXIS_STEP,
    SCHEMA_VERSION,
    TIMELINE,
    blueprint,
    log10_entity,
    profile_style,
    profiles,
    scalars,
    styles,
    variant_entities,
)
from .sdk import _first_line, _rr, _rrd_reader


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


SETTLE = 0.5  # [s of simulated time] changes of one key closer than this are one line of the text log


def _rounded(x: Any) -> Any:
    """``x`` (plain data) with its floats to 4 significant digits, as the controls show them."""
    if isinstance(x, float):
        return float(f"{x:.4g}")
    if isinstance(x, list):
        return [_rounded(v) for v in x]
    if isinstance(x, dict):
        return {k: _rounded(v) for k, v in x.items()}
    return x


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
        raise RecordingError(
            f"{path}: cannot write: only {free / 1e3:.0f} kB free on {parent} "
            f"(a recording needs at least {MIN_FREE / 1e3:.0f} kB)"
        )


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

    clock = staticmethod(time.monotonic)  # the wall clock of ``batch_seconds`` (a test gives its own)

    def __init__(
        self,
        path: str | Path,
        scenario,
        *,
        recording_id: str | None = None,
        application_id: str = APPLICATION_ID,
        batch_frames: int = 50,
        batch_seconds: float | None = None,
        truth: bool = True,
    ) -> None:
        rr = _rr()
        model = self.model = scenario.model.model
        self._scalars, self._profiles = scalars(model, truth), profiles(model, truth)  # no truth: a run on a log
        self._variants = variant_entities(scenario, truth)  # members 1… of the batch
        self.path = Path(path)
        self.scenario = scenario
        dt = scenario.numerics.dt
        self.every = max(1, round(1.0 / (scenario.run.record_rate * dt)))
        self.events: list[Event] = []
        # key → (first t, last t, value) of a change (a drag) not yet in the text log
        self._said: dict[str, tuple[float, float, Any]] = {}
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
        n_scalars = sum(len(cols) * (2 if e in LOG10 else 1) for e, cols in self._scalars.items())
        # bytes one frame takes in the file, generously (float64 scalars, float32 strips)
        self._frame_bytes = int(1.5 * (8 * n_scalars + 4 * 8 * scenario.run.profile_points)) + 64
        _check_writable(self.path)
        self.rec = rr.RecordingStream(application_id, recording_id=recording_id)
        self.recording_id = self.rec.get_recording_id()
        try:
            lengths = model.patch_lengths(scenario.plant)
            self.rec.save(self.path, default_blueprint=blueprint(model, lengths, truth, bool(self._variants)))
        except RuntimeError as e:
            self.closed = True
            raise RecordingError(f"{self.path}: cannot write: {_first_line(e)}") from None
        self.rec.send_recording_name(f"{scenario.meta.name}")
        self.rec.send_property(
            "rollobs",
            rr.AnyValues(
                schema=SCHEMA_VERSION,
                version=__version__,
                application=application_id,
                seed=scenario.run.seed,
                dt=dt,
                steps_per_frame=self.every,
                record_rate=1.0 / (self.every * dt),
                timeline=TIMELINE,
                truth=truth,
            ),
        )
        self.rec.send_property("scenario", rr.AnyValues(toml=scenario.dumps()))
        # the output grid of the profiles, as Scenario.problem() makes it
        self._xi = np.linspace(0.0, 1.0, scenario.run.profile_points)
        L = np.asarray(model.patch_lengths(scenario.plant), dtype=float)
        self._x_mm = (1000.0 * L[:, None] * self._xi).astype(np.float32)
        self._z_scale = np.array([p.z_scale for p in model.patches])
        self.rec.send_property("profiles", rr.AnyValues(xi=self._xi, L=L, z_scale=self._z_scale))
        self._send_events()
        for entity, style in styles(model, truth).items():
            self.rec.log(entity, rr.SeriesLines(**style), static=True)
        for entity, (_, _, _, name, colour, _) in self._variants.items():
            self.rec.log(entity, rr.SeriesLines(names=[name], colors=[colour], widths=[THICK]), static=True)
        for entity, (key, i) in self._profiles.items():
            label, color, radius = profile_style(model.patches[i], key)
            self.rec.log(
                entity,
                rr.LineStrips2D.from_fields(colors=[color], labels=[label], radii=[radius], show_labels=False),
                static=True,
            )
        for p, L in zip(model.patches, self._x_mm[:, -1]):
            self._axes(f"profiles/{p.name}/axes", float(L), p.y_tick, p.z_scale)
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
        if sample["z_hat"].shape[-1] != len(self._xi):  # run.profile_points changed mid-run: keep the recorded grid
            old = np.linspace(0.0, 1.0, sample["z_hat"].shape[-1])
            sample = dict(
                sample,
                **{
                    k: np.apply_along_axis(lambda f: np.interp(self._xi, old, f), -1, sample[k])
                    for k in ("z", "z_hat")
                    if k in sample
                },
            )
        t = float(sample["t"][0])
        with self._lock:
            if self.failure is not None:  # stopped by a write failure: the run goes on
                self.dropped += 1
                return
            if self.closed:
                raise RecordingError(f"{self.path}: the recording is closed")
            now = self.clock()
            if not self._frames:
                self._first_at = now
            self._frames.append((t, sample))  # one append: a Ctrl-C cannot leave half a frame
            self.frames += 1
            self.t_last = t
            if len(self._frames) >= self.batch_frames or (
                self.batch_seconds is not None and now - self._first_at >= self.batch_seconds
            ):
                self._send_frames()

    @property
    def sent(self) -> int:
        """Frames handed to Rerun so far (the rest wait in the buffer)."""
        return self._sent

    def send(self) -> None:
        """Send the buffered frames now (a paused run: nothing waits in memory)."""
        with self._lock:  # after a failure the buffer stays empty; an empty one sends nothing
            if not self.closed:
                self._send_frames()

    def _axes(self, entity: str, L: float, y: float, z_scale: float) -> None:
        """A patch view's axes (static): ξ·L from 0 to L and the deflection from −y to y
        [mm], ticks every ``AXIS_STEP`` mm and at L, labelled in true mm (Rerun's 2D y points
        down, and the deflection is drawn upward: −z, at ×``z_scale`` as the strips)."""
        rr = _rr()
        label_y, y = y, z_scale * y
        ticks = np.r_[np.arange(0.0, L - AXIS_STEP / 2, AXIS_STEP), L]  # and L itself, no label too near it
        strips = [[[0.0, 0.0], [L, 0.0]], [[0.0, -y], [0.0, y]]]
        strips += [[[x, -0.04 * y], [x, 0.04 * y]] for x in ticks]
        self.rec.log(entity, rr.LineStrips2D(strips, colors=[(150, 150, 150)], radii=[0.08]), static=True)
        at = [[x, 0.12 * y] for x in ticks] + [[-0.02 * L, -y], [-0.02 * L, y]]
        labels = [f"{x:g} mm" for x in ticks] + [f"+{label_y:g} mm", f"−{label_y:g} mm"]
        self.rec.log(
            f"{entity}/ticks",
            rr.Points2D(at, labels=labels, radii=[0.01], colors=[(150, 150, 150)], show_labels=True),
            static=True,
        )

    def event(self, ev: Event) -> None:
        """Record a parameter change at its time and keep it in the ``events`` property;
        the text log gets one line per settled change (``SETTLE``)."""
        with self._lock:
            if self.closed and self.failure is None:
                raise RecordingError(f"{self.path}: the recording is closed")
            self.events.append(ev)
            if self.failure is not None:
                return
            said = self._said.get(ev.key)
            if said is not None and ev.t - said[1] < SETTLE:  # the same drag: one line once it settles
                self._said[ev.key] = (said[0], float(ev.t), ev.value)
            else:
                self._say(ev.key)
                self._said[ev.key] = (float(ev.t), float(ev.t), ev.value)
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
                        self._say()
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
            self.failure = (
                f"{self.path}: {reason}: recording stopped at t = {t:.4g} s, the file is complete up to "
                f"there; the run went on unrecorded"
            )
        else:
            self.failure = (
                f"{self.path}: {reason} ({where}): the file ends early without footer (replay reads "
                f"it as far as it goes); the run went on unrecorded"
            )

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

    def __enter__(self) -> RrdWriter:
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
    def _say(self, key: str | None = None, before: float | None = None) -> None:
        """Write the text log's line of the change of ``key`` (None: of every key whose
        last change is more than ``SETTLE`` s before ``before``; or all, without it)."""
        rr = _rr()
        keys = (
            [key]
            if key is not None
            else [k for k, (_, last, _) in self._said.items() if before is None or last < before - SETTLE]
        )
        for k in keys:
            if k not in self._said:
                continue
            first, last, value = self._said.pop(k)
            text = f"{k} = {json.dumps(_rounded(_jsonable(value)), ensure_ascii=False)}"
            if last > first:
                text += f" (changed over t = {first:.2f}–{last:.2f} s)"
            self.rec.send_columns(
                "events",
                indexes=[rr.TimeColumn(TIMELINE, duration=[first])],
                columns=rr.TextLog.columns(text=[text], level=["INFO"]),
            )
            self._chunks += 1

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
        need = self._frame_bytes * (n + self.batch_frames) + 400 * (self._chunks + 2 * len(self._scalars)) + _MARGIN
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

        A = np.column_stack(
            [series(k) if c is None else series(k)[:, c] for cols in self._scalars.values() for k, c, _ in cols]
        )
        j = 0
        for entity, cols in self._scalars.items():
            k = len(cols)
            self.rec.send_columns(
                entity, indexes=index, columns=rr.Scalars.columns(scalars=A[:, j : j + k]).partition([k] * n)
            )
            if entity in LOG10:  # as the dashboard draws them (dashboard.plots._log)
                with np.errstate(divide="ignore", invalid="ignore"):
                    logs = np.log10(np.maximum(A[:, j : j + k], 1e-14))
                self.rec.send_columns(
                    log10_entity(entity), indexes=index, columns=rr.Scalars.columns(scalars=logs).partition([k] * n)
                )
            j += k
        for entity, (m, key, c, _, _, log) in self._variants.items():
            v = np.stack([f[1][key][m] for f in self._frames]).astype(float)
            v = (v if c is None else v[:, c])[:, None]
            if log:
                with np.errstate(divide="ignore", invalid="ignore"):
                    v = np.log10(np.maximum(v, 1e-14))
            self.rec.send_columns(entity, indexes=index, columns=rr.Scalars.columns(scalars=v).partition([1] * n))
        for entity, (key, patch) in self._profiles.items():
            with np.errstate(over="ignore", invalid="ignore"):  # a diverging run: inf is the honest value
                y = (-1000.0 * self._z_scale[patch] * series(key)[:, patch]).astype(np.float32)
            pts = np.stack([np.broadcast_to(self._x_mm[patch], y.shape), y], axis=-1)  # (n, n_xi, 2)
            self.rec.send_columns(
                entity, indexes=index, columns=rr.LineStrips2D.columns(strips=np.ascontiguousarray(pts))
            )
        self._frames = []
        self._sent += n
        self._t_sent = times[-1]
        self._chunks += len(self._scalars) + len(LOG10) + len(self._profiles) + len(self._variants)
        self._say(before=times[-1])  # the drags that settled before these frames
