"""The viser dashboard: controls, streaming uPlot plots, the 3D view, recording and
playback. On its own, one ``LiveRun`` and one page shared by every browser tab; in a
classroom (``classroom``, docs/classroom.md), a page per browser by its role.

Threads (docs/architecture.md, "Threads"): the simulation thread (``LiveRun``) owns the state; viser
callbacks (a pool of threads) only enqueue commands or swap the playback source; the
UI thread here pushes each new immutable ``Snapshot`` (``PUBLISH_HZ``, and one at once
after an edit) to the browser inside ``server.atomic()``. Scene nodes and controls are made once;
the charts once per set of observer variants (``plots.Plots._use``: six each, the other sets hidden).

Here: ``Dashboard`` (the server, the run, the UI loop) and ``Page`` (the controls and
their callbacks, on one GUI: the server's, or one browser's). Its
parts: the six charts (``plots.Plots``), the status and readout text
(``readouts``), the time step that goes with a scheme (``numerics``), the 3D view
(``scene``); viser's internals are reached only through ``guard``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import html
import io
import math
import sys
import tempfile
import threading
import time
import traceback
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import viser

from ..errors import RecordingError
from ..io.export import csv_bytes
from ..io.logs import LogError, parse_log, read_log
from ..io.rrd import read as read_recording
from ..models import files
from ..models.base import VARIANTS
from ..scenario import Scenario, ScenarioError, bundled, load, resolve, to_dict
from ..scenario.runs import MODEL_ERROR, apply_variation, model_error, varied_key
from ..scenario.schema import MAX_VARIANTS
from ..scenario.schema import VARIANT_GAINS as GAINS
from . import compare, readouts
from .assets import help_markdown
from .classroom import MAX_PRIVATE, PRESENTER, PRIVATE, VIEWER, VIEWER_HZ, Classroom
from .clients import drain, notify
from .guard import KEYS_STAY_IN_CONTROLS, on_upload_start, serialize_callbacks, uuid_of
from .guard import install as install_guard
from .lecture import CSS as LECTURE_CSS
from .lecture import PLOT_HEIGHT, SIDEBAR, Lecture, LectureState, lecture_model
from .live import MAX_WINDOW, PLOT_RATE, SPEEDS, LiveRun, Snapshot
from .numerics import lambda_max
from .numerics import switched as switched_numerics
from .playback import Playback
from .plots import ALIGNS, HEIGHT, LEGEND_CSS, UNPINNED_CSS, Pin, Plots, pin_of
from .tuning import MapTab

UI_HZ = 25.0  # frames per second in playback (live frames follow the snapshots)
TEXT_HZ = 5.0  # status and readout text updates per second while time runs
MAX_UPLOAD = 200 * 1024 * 1024  # bytes
# the first input's signal: two sines (A, ω and A/5, 2ω: the paper's steering), one, the
# offset alone, or the scenario's own (a lane change, a chirp, a table, …) on the offset
STEERING_TYPES = ("paper: two sines", "one sine", "manual only", "scenario's own signal")
SEGMENTS = ("8", "16", "32", "64")
DXI = ("0.05", "0.02", "0.01")
EDITS_FROM = ("from now", "from the log's start")  # on a log, where a gain edit re-runs the observer
VARIANT_ACTIONS = ("Rename", "Remove", "Make main")
# "Add a preset": the main observer's gains with one of them scaled
PRESETS = {"Γ ×10": ("Gamma", 10.0), "q ÷ 3": ("q", 1 / 3), "ψ ×10": ("psi", 10.0)}
# the chosen variant's gain boxes: label and range (the main observer's sliders')
VARIANT_BOXES = {
    "q": ("its q [1/s]", 1.0, 1e4),
    "rho": ("its ϱ [1/s]", 0.1, 1e4),
    "psi": ("its ψ [1/s]", 0.1, 1e4),
    "Gamma": ("its Γ", 1.0, 1e12),
}  # on the variant chosen (rename: to the name typed)


class LogSlider:
    """A slider over log₁₀ of a positive value, with marks at the decades (every few
    decades over a wide range); the label shows the value itself, and the page hides
    the slider's number box, which would show the exponent (``Dashboard._style``).

    With ``unit`` (the gains), ÷10 and ×10 buttons, and a text box beside it that takes a
    typed value such as ``5e4`` and holds it exactly (the slider's position is only log₁₀ of it). A typed value is
    applied once the typing has paused for ``TYPED_SETTLE`` s, so that "5", "5e" on
    the way to "5e4" are never run; one that is no number in range is not applied, and
    the listeners hear of it (``on_refused``). ``on_change(fn)``: fn(event) after each
    change by a user, from the slider or the box."""

    TYPED_SETTLE = 0.6  # [s]

    def __init__(
        self,
        gui,
        name: str,
        lo: float,
        hi: float,
        value: float,
        hint: str,
        step: float = 0.02,
        suffix: str = "",
        unit: str | None = None,
    ) -> None:
        self.name, self.suffix = name, suffix
        e0, e1 = math.log10(lo), math.log10(hi)
        decades = range(math.ceil(e0), math.floor(e1) + 1)
        stride = max(1, math.ceil(len(decades) / 6))
        marks = tuple((float(e), readouts.fmt(10.0**e)) for e in decades[::stride])
        self.lo, self.hi = lo, hi
        self.exact = float(np.clip(value, lo, hi))
        self.handle = gui.add_slider(
            self._label(value),
            min=e0,
            max=e1,
            step=step,
            initial_value=float(np.clip(math.log10(value), e0, e1)),
            marks=marks,
            hint=hint,
        )
        self.handle.on_update(self._from_slider)
        self._listeners: list[Callable] = []
        self._refused: list[Callable] = []
        self.box = None
        if unit is not None:
            self.box = gui.add_text(
                f"{name} [{unit}]" if unit else name,
                initial_value=readouts.exact(self.exact),
                hint=f"Type a value from {readouts.fmt(lo)} to {readouts.fmt(hi)} (e.g. 5e4)",
            )
            self.box.on_update(self._from_box)
            self.scale_buttons = gui.add_button_group(
                f"{name} ×/÷", ("÷10", "×10"), hint=f"{name} ten times smaller or larger"
            )
            self.scale_buttons.on_click(self._scaled)
        self._timer: threading.Timer | None = None
        self._lock = threading.Lock()

    def _label(self, v: float) -> str:
        return f"{self.name} = {readouts.fmt(v)}{self.suffix}"

    def label(self, v: float) -> str:
        """The slider's label at the value ``v`` (the value, not its log₁₀)."""
        return self._label(v)

    @property
    def value(self) -> float:
        return self.exact

    def on_change(self, fn: Callable) -> None:
        self._listeners.append(fn)

    def on_refused(self, fn: Callable) -> None:
        """fn(event, message) when a typed value is not applied."""
        self._refused.append(fn)

    def show(self, v: float) -> None:
        """Set from Python (fires on_update with client None, which callers ignore)."""
        self.exact = float(np.clip(v, self.lo, self.hi))
        self.handle.value = math.log10(self.exact)
        self.relabel()

    def relabel(self) -> None:
        self.handle.label = self._label(self.value)
        if self.box is not None and _parse(self.box.value) != self.exact:
            self.box.value = readouts.exact(self.exact)

    def _from_slider(self, event) -> None:
        if event.client is not None:  # a drag or a key: the slider's value is the value
            self.exact = 10.0 ** float(self.handle.value)
        self.relabel()
        for fn in self._listeners:
            fn(event)

    def _from_box(self, event) -> None:
        if event.client is None:
            return
        with self._lock:  # apply once the typing pauses
            if self._timer is not None:
                self._timer.cancel()
            self._timer = threading.Timer(self.TYPED_SETTLE, self._typed, args=(event,))
            self._timer.daemon = True
            self._timer.start()

    def _scaled(self, event) -> None:
        """÷10 or ×10, kept within the range; exact (5e3 ×10 is 5e4, not 10^4.699)."""
        v = float(np.clip(self.exact * (10.0 if event.target.value == "×10" else 0.1), self.lo, self.hi))
        self._set(float(f"{v:.12g}"), event)

    def _typed(self, event) -> None:
        text = str(self.box.value).strip()
        v = _parse(text)
        if v is None or not self.lo <= v <= self.hi:
            self.box.value = readouts.exact(self.exact)  # the box shows the value in force again
            for fn in self._refused:
                fn(
                    event,
                    f"{self.name}: {text[:30]!r} is not a number from {readouts.fmt(self.lo)} "
                    f"to {readouts.fmt(self.hi)}; {self.name} stays {readouts.exact(self.exact)}",
                )
            return
        self._set(v, event)

    def _set(self, v: float, event) -> None:
        """A value from the box or the buttons: held exactly, the slider moved, the
        listeners told (unless it is the value already)."""
        if v == self.exact:
            return
        self.exact = v
        self.handle.value = math.log10(v)  # fires _from_slider without a client: relabel only
        for fn in self._listeners:
            fn(event)


def same_model(scenario: Scenario, model) -> None:
    """A ``ScenarioError`` line unless ``scenario`` is of ``model``, the one whose
    controls, plots and 3D view a dashboard has (a server serves one model)."""
    if scenario.model.model is not model and scenario.model.name != model.name:
        raise ScenarioError(
            f"model.name: this dashboard serves the {model.name} model, not {scenario.model.name!r}; "
            f"start `rollobs serve` with a scenario of {scenario.model.name!r} for it"
        )


def read_traj(path: Path, name: str):
    """The Trajectory of a recording; ``RecordingError`` (one line) if it cannot be read."""
    with warnings.catch_warnings():  # a file cut short says so in traj.status/message
        warnings.simplefilter("ignore", UserWarning)
        traj = read_recording(path)
    if len(traj.t) < 1:
        raise RecordingError(f"{name}: the recording holds no frames")
    return traj


def same_model_traj(traj, name: str, model) -> None:
    """``RecordingError`` (one line) unless the recording is of ``model``."""
    try:
        same_model(traj.scenario, model)
    except ScenarioError as e:
        raise RecordingError(f"{name}: {e}") from None


def _parse(text) -> float | None:
    try:
        v = float(str(text).strip())
    except ValueError:
        return None
    return v if math.isfinite(v) else None


class Dashboard:
    """``Dashboard(scenario).start()`` serves; ``stop()`` stops everything and frees the port.

    Every browser shares one page (``Page`` on viser's shared GUI), unless
    ``classroom``: then each browser has its own (``classroom.Classroom``), a viewer's
    unless it carries the presenter's token. The shared page's parts are reached as the
    dashboard's own (``dash.q``, ``dash.plots``, …: tests and the bench drive them)."""

    def __init__(
        self,
        scenario: Scenario | str | Path | None = None,
        *,
        host: str = "127.0.0.1",
        port: int = 8080,
        name: str | None = None,
        running: bool = True,
        speed: float = 1.0,
        max_upload: int = MAX_UPLOAD,
        record_dir: str | Path | None = None,
        replay: str | Path | None = None,
        start_on_browser: bool = False,
        lecture: bool = False,
        log: str | Path | None = None,
        stop_at_end: bool = False,
        classroom: bool = False,
        max_private: int = MAX_PRIVATE,
    ) -> None:
        """``running``: the run goes from the start (``start_on_browser``: from the
        first browser's connection on); ``lecture``: paused at t = 0, the Lecture tab
        and a projector's page (``dashboard/lecture.py``); ``log``: the observer on a
        measurement log (docs/logs.md) in place of the simulated plant; ``stop_at_end``:
        the live run stops at its scenario's end and says so, and *Run* goes on past it
        (``rollobs serve``'s, unless ``--run-on``); ``classroom``: one presenter (the
        page opened at ``presenter_url``), viewers, and at most ``max_private`` private
        runs (docs/classroom.md). The scenario is ``paper_mu_split`` unless given, or
        the recording's when there is one to replay: its model's controls, plots and 3D
        view are the page's."""
        # a file to replay is read before any server starts (a bad one is one line, no port taken)
        traj = read_traj(Path(replay), Path(replay).name) if replay is not None else None
        if scenario is None:
            scenario = traj.scenario if traj is not None else "paper_mu_split"
            name = name or (Path(replay).stem if traj is not None else None)
        if not isinstance(scenario, Scenario):
            path = resolve(str(scenario))
            name = name or (str(scenario) if str(scenario) in bundled() else path.stem)
            scenario = load(path)
        self.model = scenario.model.model  # its controls, plots and 3D view are the page's
        if traj is not None:
            same_model_traj(traj, Path(replay).name, self.model)
        if lecture:
            lecture_model(self.model)
        self.name = name or scenario.meta.name
        self.max_upload = max_upload
        self._tmp = Path(tempfile.mkdtemp(prefix="rollobs-dash-"))
        self.lecture = lecture
        self.lecture_state = LectureState()  # the step taken, which every page of the lecture shows
        running = running and replay is None and not lecture
        measured = read_log(log) if log is not None else None  # a bad log is one line, before any port is taken
        self.live = LiveRun(
            scenario,
            name=self.name,
            running=running and not start_on_browser,
            speed=speed,
            record_dir=record_dir or self._tmp,
            log=measured,
            stop_at_end=stop_at_end,
        )
        with contextlib.redirect_stdout(io.StringIO()):  # viser's banner: `serve` prints the URL itself
            self.server = viser.ViserServer(host=host, port=port, label="rollobs", verbose=False)
        self.host = host
        self._stop = threading.Event()
        self._ui_thread: threading.Thread | None = None
        self.frames = 0  # UI frames pushed (for tests and the bench)
        self._reported: set[str] = set()
        self.server.gui.configure_theme(show_share_button=False, brand_color=(31, 90, 200), control_width="large")
        if self.model.scene is not None:
            cam = self.server.initial_camera
            cam.position, cam.look_at, cam.up = self.model.scene.camera
        self._register_upload_limit()
        self.classroom = Classroom(self, Page, max_private) if classroom else None
        # the page every browser shares; in a classroom, each browser's own (``Classroom``)
        self.page = Page(self, self.live, self.server.gui, self.server.scene) if not classroom else None
        self.guard = install_guard(self.server, self.max_upload, notify)  # checks what browsers send
        if running and start_on_browser:
            self._run_on_first_browser()
        if traj is not None and self.page is not None:
            self.page.play(traj, Path(replay).name)

    # without a classroom the Dashboard is its one page too: what is the page's reads and
    # writes through to it (``d.playback``, ``d.show``)
    def __getattr__(self, name: str):
        page = self.__dict__.get("page")
        if page is None or name.startswith("__"):
            raise AttributeError(name)
        return getattr(page, name)

    def __setattr__(self, name: str, value) -> None:
        page = self.__dict__.get("page")
        if page is not None and name not in self.__dict__ and not hasattr(type(self), name) and hasattr(page, name):
            setattr(page, name, value)
        else:
            object.__setattr__(self, name, value)

    def _run_on_first_browser(self) -> None:
        """The run starts when the first browser opens the page (not before: a page
        opened late would have missed its start)."""
        started = threading.Event()

        def connected(client) -> None:
            if not started.is_set():
                started.set()
                self.live.run()

        self.server.on_client_connect(connected)

    # --- lifecycle ---------------------------------------------------------------------
    @property
    def port(self) -> int:
        return self.server.get_port()

    @property
    def tmp_dir(self) -> Path:
        """The server's own temporary folder (uploads while they are read; recordings
        without ``record_dir``)."""
        return self._tmp

    @property
    def alive(self) -> bool:
        """Whether its UI thread or the simulation thread still runs."""
        return (self._ui_thread is not None and self._ui_thread.is_alive()) or self.live.alive

    @property
    def url(self) -> str:
        host = "127.0.0.1" if self.host in ("127.0.0.1", "localhost") else self.host
        return f"http://{host}:{self.port}"

    @property
    def presenter_url(self) -> str:
        """The URL whose page is the presenter's (the classroom's token in it); ``url`` without a classroom."""
        return self.url if self.classroom is None else f"{self.url}/?token={self.classroom.token}"

    def start(self) -> Dashboard:
        self.live.start()
        self._ui_thread = threading.Thread(target=self._ui_loop, name="rollobs-ui", daemon=True)
        self._ui_thread.start()
        return self

    def stop(self) -> None:
        """Finalise a recording, join both threads, stop the server (port freed)."""
        self._stop.set()
        try:
            if self.page is not None:
                self.page.map_tab.stop()
            if self._ui_thread is not None:
                self._ui_thread.join(5.0)
            if self.classroom is not None:
                self.classroom.stop()
        finally:
            try:
                self.live.stop()
            finally:
                with contextlib.redirect_stdout(io.StringIO()):  # viser's "Server stopped" (its thread is joined)
                    self.server.stop()

    def __enter__(self) -> Dashboard:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def _register_upload_limit(self) -> None:
        """Refuse an upload over the limit as soon as the browser announces its size,
        before viser buffers it (viser has no limit of its own)."""

        def check(client, filename: str, size_bytes: int) -> bool:
            if size_bytes <= self.max_upload:
                return True
            if client is not None:
                notify(
                    client,
                    "Upload refused",
                    f"{filename}: {size_bytes / 2**20:.0f} MB is over the {self.max_upload / 2**20:.0f} MB limit",
                    "red",
                )
            return False

        on_upload_start(self.server, check)

    # --- the UI thread ---------------------------------------------------------------------
    def _ui_loop(self) -> None:
        """A frame for each new live snapshot as it is published, else (playback,
        notices, private runs) every 1/UI_HZ s."""
        while not self._stop.is_set():
            self.live.published.wait(1.0 / UI_HZ)
            self.live.published.clear()
            try:
                self._frame()
            except Exception as e:  # keep serving; report each kind of failure once
                # a failed frame is not marked shown: the next pass sends the snapshot again
                text = f"{type(e).__name__}: {e}"
                if text in self._reported:
                    continue
                self._reported.add(text)
                if isinstance(e, RuntimeError) and "mutated during iteration" in str(e):
                    # viser's AsyncMessageBuffer.push sets an asyncio.Event from this
                    # thread; with many clients its event loop may be changing the
                    # Event's waiters at that moment (viser 1.1)
                    print(
                        f"rollobs dashboard: a UI frame raced with viser's event loop ({text}); sent again",
                        file=sys.stderr,
                    )
                    continue
                traceback.print_exc()
                print(f"rollobs dashboard: UI frame failed: {text}", file=sys.stderr)

    def _frame(self) -> None:
        if self.classroom is not None:
            self.frames += self.classroom.frame()
            return
        for title, body, color in drain(self.live.notices):
            for c in list(self.server.get_clients().values()):
                notify(c, title, body, color)
        if self.server.get_clients() and self.page.frame():
            self.frames += 1


class Page:
    """One page: its controls, plots, readouts and 3D view, for one run (``live``), built
    on one GUI and scene (viser's shared ones, or one browser's own: ``client``).

    ``role``: ``presenter`` (every control), ``viewer`` (the run seen, nothing that
    changes it: the readouts, the plots, the 3D view, the lecture's sentences, and
    *Try it yourself*) or ``private`` (a viewer's own run: the Run and Tune controls,
    and *Back to the lecture*). Built on the UI thread; its callbacks only enqueue."""

    def __init__(self, dash: Dashboard, live: LiveRun, gui, scene, client=None, role: str = PRESENTER) -> None:
        self.dash, self.live, self.gui, self.client, self.role = dash, live, gui, client, role
        self.model, self.name, self.lecture = dash.model, dash.name, dash.lecture and role != PRIVATE
        self.max_upload, self._tmp = dash.max_upload, dash.tmp_dir
        self.controls_on = role != VIEWER  # the run's controls (a viewer has none)
        self.full = role == PRESENTER  # the Map, the Record tab, uploads, playback and logs
        self.playback: Playback | None = None
        self._shown: Snapshot | None = None  # the snapshot on the page (forced again by None)
        self._shown_mode = "live"
        self._pushed_at = -math.inf  # (monotonic) when the page last got a snapshot
        self._synced: tuple | None = None
        self._md_cache: dict[int, str] = {}
        self._pin: Pin | None = None
        self.table: list[dict] = []  # the comparison table's rows, once computed
        self._table_thread: threading.Thread | None = None
        self._theta_touched = [0.0] * len(self.model.patches)
        self._theta_shown: np.ndarray | None = None
        self._text_at = 0.0
        self._build(gui, scene)
        serialize_callbacks(gui)  # each callback under a lock of its own (``guard``)

    @property
    def pin(self) -> Pin | None:
        """The pinned run ("Restart and compare"), None without one."""
        return self._pin

    def _snapshot(self) -> Snapshot | None:
        pb = self.playback
        return pb.snapshot() if pb is not None else self.live.latest

    def frame(self) -> bool:
        """Push the newest snapshot, if it is not on the page yet (UI thread); whether one was."""
        snap = self._snapshot()
        if snap is None or snap is self._shown:
            return False
        now = time.monotonic()
        if self.role == VIEWER and now - self._pushed_at < 1.0 / VIEWER_HZ:
            return False  # a room of viewers at a lower rate than the lecture's own page
        self._pushed_at = now
        with self.client.atomic() if self.client is not None else self.dash.server.atomic():
            self.show(snap)
        self._shown = snap
        return True

    def close(self, gone: bool = False) -> None:
        """End what the page runs (a tuning map, cancelled, not waited for) and, unless
        its browser is ``gone``, remove this browser's own page (its GUI and scene)
        before it gets another."""
        map_tab = getattr(self, "map_tab", None)  # (the presenter's alone)
        if map_tab is not None:
            map_tab.cancel()
        if self.client is not None and not gone:
            self.client.gui.reset()
            self.client.scene.reset()

    # --- the page -----------------------------------------------------------------------
    def _build(self, gui, scene) -> None:
        snap = self.live.latest
        sc = snap.scenario
        view = self.model.scene
        self.scene = view.make(scene, sc.plant) if view is not None else None
        main = gui.main_panel
        main.dock_left()
        main.set_width(SIDEBAR if self.lecture else 420)
        self.status_md = gui.add_markdown("**rollobs** starting…")
        self.room_md = gui.add_markdown("", visible=self.dash.classroom is not None and self.role != VIEWER)
        if self.role == PRIVATE:
            gui.add_markdown("**Your own run**, from the lecture as it was: only this page sees it.")
            self.back_btn = gui.add_button("Back to the lecture", icon=viser.Icon.ARROW_BACK_UP, color="red")
            self.back_btn.on_click(lambda e: self.dash.classroom.back(self.client))
        if self.full:
            self._build_playback(gui)
            self._build_log(gui)
        self.tabs = gui.add_tab_group()
        if self.lecture:
            with self.tabs.add_tab("Lecture", viser.Icon.SCHOOL):
                self.lecture_tab = Lecture(gui, self, self.dash.lecture_state, controls=self.controls_on)
        if self.role == VIEWER:
            with self.tabs.add_tab("Watch", viser.Icon.EYE):
                self._build_watch(gui, sc)
        else:
            with self.tabs.add_tab("Run", viser.Icon.PLAYER_PLAY):
                self._build_run(gui, sc)
            with self.tabs.add_tab("Tune", viser.Icon.SETTINGS):
                self._build_tune(gui, sc)
        if self.full:
            with self.tabs.add_tab("Map", viser.Icon.GRID_DOTS):
                self.map_tab = MapTab(gui, self.live, lambda *notice: self.live.notices.put(notice))
            with self.tabs.add_tab("Record", viser.Icon.PLAYER_RECORD):
                self._build_record(gui)
        with self.tabs.add_tab("Help", viser.Icon.HELP):
            gui.add_markdown(help_markdown())
        # the plots, in one panel (lecture mode: the three charts of the step taken)
        self.plot_panels = [gui.add_panel()]
        tabs = tuple(p.add_tab("Plots", viser.Icon.CHART_LINE) for p in self.plot_panels)
        self.plots = Plots(gui, snap, PLOT_HEIGHT if self.lecture else HEIGHT, tabs, lecture=self.lecture)
        for p in self.plot_panels:
            p.dock_right()
        if self.lecture:
            self.lecture_tab.layout()
        else:
            self.plot_panels[0].set_width(
                560 if self.scene is not None else 1100
            )  # no 3D view: the plots take its room
        self._style(gui)

    def _build_watch(self, gui, sc: Scenario) -> None:
        """A viewer's tab: what the run is and shows, and a run of one's own."""
        self.scenario_md = gui.add_markdown(_description(sc))
        gui.add_markdown("**Readouts**")
        self.readout_md = gui.add_markdown("")
        self.try_btn = gui.add_button(
            "Try it yourself",
            icon=viser.Icon.FLASK,
            hint="Your own run, from the lecture as it is now, with its controls: only your page sees it",
        )
        self.try_btn.on_click(lambda e: self.dash.classroom.fork(self.client))
        gui.add_markdown(
            "<small>You are watching the presenter's run: it changes only from the presenter's page.</small>"
        )

    def _style(self, gui) -> None:
        """Page CSS: the log sliders' number boxes would show the exponent, so they are
        hidden (the label carries the value). viser puts a handle's uuid in the DOM id
        of its slider; the number box is the slider's next sibling."""
        names = ("speed", "q", "rho", "psi", "gamma", "pb_speed")
        logs = [sl for n in names if (sl := getattr(self, n, None)) is not None]  # those this role has
        hide = ", ".join(f'[id="{uuid_of(sl.handle)}"] + .mantine-NumberInput-root' for sl in logs)
        gui.add_html(
            f"<style>{hide} {{ display: none; }} {LEGEND_CSS}</style>"
            + (LECTURE_CSS + self.lecture_tab.css if self.lecture else "")
            + KEYS_STAY_IN_CONTROLS
        )
        self.pin_css = gui.add_html(UNPINNED_CSS)  # no pin: its legend entries hide (``_show_pin_controls``)

    def _build_run(self, gui, sc: Scenario) -> None:
        names = list(bundled(self.model.name))
        if self.name not in names:
            names.insert(0, self.name)
        self.scenario_dd = gui.add_dropdown(
            "Scenario", tuple(names), initial_value=self.name, hint="The bundled scenarios; switching starts a new run"
        )
        self.scenario_dd.on_update(self._on_scenario)
        self.scenario_md = gui.add_markdown(_description(sc))
        self.run_buttons = gui.add_button_group(
            "Run control",
            ("Run", "Pause", "Step"),
            hint=f"Step: one plot frame, {1.0 / PLOT_RATE:g} s of simulated time, then pause",
        )
        self.run_buttons.on_click(self._on_run_buttons)
        self.reset_btn = gui.add_button(
            "Reset", icon=viser.Icon.REFRESH, color="gray", hint="Back to t = 0 with the scenario's own settings"
        )
        self.reset_btn.on_click(lambda e: self.live.reset())
        self.restart_btn = gui.add_button(
            "Restart with these settings",
            icon=viser.Icon.PLAYER_SKIP_BACK,
            color="gray",
            hint="Back to t = 0 keeping the sliders as they are",
        )
        self.restart_btn.on_click(lambda e: self.live.restart())
        self.speed = LogSlider(
            gui,
            "Speed",
            *SPEEDS,
            1.0,
            "Simulated seconds per wall-clock second "
            "(as far as the machine allows: the status line shows what is achieved)",
            step=0.01,
            suffix="×",
        )
        self.speed.on_change(self._on_speed)
        self.window = gui.add_slider("Plot window [s]", min=2.0, max=MAX_WINDOW, step=1.0, initial_value=10.0)
        self.window.on_update(self._on_window)
        gui.add_markdown("**Readouts**")
        self.readout_md = gui.add_markdown("")
        self.pin_btn = gui.add_button(
            "Pin this run",
            icon=viser.Icon.PIN,
            hint="Keep this run's θ̂ and error traces since t = 0 as a faint reference",
        )
        self.pin_btn.on_click(lambda e: self.pin_now())
        self.compare_btn = gui.add_button(
            "Restart and compare",
            icon=viser.Icon.PIN,
            color="gray",
            hint="Pin this run, then restart from t = 0 with the sliders as they are",
        )
        self.compare_btn.on_click(self._on_compare)
        self.align_dd = gui.add_dropdown(
            "Align pin on",
            ALIGNS,
            initial_value=ALIGNS[0],
            visible=False,
            hint="run start: both runs count from t = 0; friction change: the "
            "pinned run's last friction change is drawn at this run's",
        )
        self.align_dd.on_update(lambda e: self._redraw())
        self.pin_md = gui.add_markdown("", visible=False)
        self.unpin_btn = gui.add_button("Clear pin", color="gray", visible=False)
        self.unpin_btn.on_click(self._on_unpin)
        with gui.add_folder("Comparison table", expand_by_default=False):
            gui.add_markdown(
                "<small>The figures `rollobs sweep` reports, for the main observer and each variant "
                "with the settings now, from t = 0 to the scenario's end, and for the pinned run "
                "(from what the pin keeps: 20 samples a second, then the last minute at 100).</small>"
            )
            self.table_btn = gui.add_button("Compute the table", icon=viser.Icon.TABLE)
            self.table_btn.on_click(lambda e: self.compute_table())
            self.table_md = gui.add_markdown("")
            self.table_csv_btn = gui.add_button(
                "Download table (CSV)", icon=viser.Icon.FILE_SPREADSHEET, color="gray", disabled=True
            )
            self.table_csv_btn.on_click(self._on_table_csv)
        self.view_btn = gui.add_button(
            "Reset the 3D view",
            icon=viser.Icon.CAMERA,
            color="gray",
            hint=self.model.scene.hint if self.model.scene else "",
            visible=self.model.scene is not None,
        )
        self.view_btn.on_click(self._on_reset_view)
        self.save_btn = gui.add_button(
            "Save settings (.toml)",
            icon=viser.Icon.DEVICE_FLOPPY,
            hint="Download the current settings as a scenario that `rollobs run` accepts",
        )
        self.save_btn.on_click(self._on_save)
        self.csv_btn = gui.add_button(
            "Download CSV (window)", icon=viser.Icon.FILE_SPREADSHEET, hint="The series of the plot window at full rate"
        )
        self.csv_btn.on_click(self._on_csv)

    def _build_tune(self, gui, sc: Scenario) -> None:
        self.controls: list[tuple[Any, Callable[[Scenario], None]]] = []  # (handle, sync from scenario)
        with gui.add_folder("Friction (plant)"):
            gui.add_markdown(
                "Grip goes as μ/θ: **a larger θ is a more slippery road** "
                "(θ ≈ 3 is ice-like). The observer does not see these."
            )
            self.theta = []
            patches = self.model.patches
            lo, hi, step = self.model.controls.theta
            whole = [float(k) for k in range(math.ceil(lo), math.floor(hi) + 1) if lo < k < hi]
            for i, patch in enumerate(patches):
                v = sc.friction.schedules[i][0][1]
                h = gui.add_slider(
                    f"θ{i + 1} {patch.name}" if len(patches) > 1 else f"θ {patch.name}",
                    min=lo,
                    max=hi,
                    step=step,
                    initial_value=self._in_theta_range(v),
                    marks=((lo, "grippy"), *((k, f"{k:g}") for k in whole), (hi, "slippery")),
                    hint=f"True friction parameter of the {patch.name} patch, from now on "
                    "(larger θ = more slippery road)",
                )
                h.on_update(self._on_theta(i))
                self.theta.append(h)
            self.jump_btn = gui.add_button("Friction jump now", icon=viser.Icon.BOLT)
            self.jump_btn.on_click(lambda e: self.jump_now())
        with gui.add_folder("Observer gains (log scale)"):
            ob = sc.observer
            self.q = LogSlider(
                gui, "q", 1.0, 1e4, ob.q, "Observer error decay rate [1/s]: L1 = −(A1 + qI)A2⁻¹", unit="1/s"
            )
            self.rho = LogSlider(gui, "ϱ", 0.1, 1e4, ob.rho, "Filter gain ϱ [1/s]", unit="1/s")
            self.psi = LogSlider(gui, "ψ", 0.1, 1e4, ob.psi, "Forgetting rate ψ [1/s]", unit="1/s")
            self.gamma = LogSlider(
                gui,
                "Γ",
                1.0,
                1e12,
                ob.Gamma[0],
                "Adaptation gain Γ (both axles); Γ ≥ 1e11 through the initial transient makes the run diverge",
                unit="",
            )
            for sl, key in (
                (self.q, "observer.q"),
                (self.rho, "observer.rho"),
                (self.psi, "observer.psi"),
                (self.gamma, "observer.Gamma"),
            ):
                sl.on_change(self._on_log(sl, key, pair=key == "observer.Gamma"))
                sl.on_refused(lambda event, message: notify(event.client, "Not applied", message, "yellow"))
            self.vx_ratio = gui.add_slider(
                self.model.controls.speed_ratio,
                min=0.5,
                max=1.5,
                step=0.01,
                initial_value=float(ob.vx_hat_ratio),
                hint="The observer PDE's transport speed relative to the truth",
            )
            self.vx_ratio.on_update(self._on_simple("observer.vx_hat_ratio"))
        self.model_error: dict[str, Any] = {}  # observer.model_error.KEY → its slider [%]
        if self.model.controls.model_error:
            with gui.add_folder("Model error (observer)", expand_by_default=False):
                gui.add_markdown(
                    "<small>The observer's model off the plant's, per parameter, in % (the plant keeps "
                    "its own; docs/model-error.md). Only what enters Σ biases θ̂.</small>"
                )
                for name in self.model.controls.model_error:
                    key = MODEL_ERROR + name
                    h = gui.add_slider(
                        f"{name} [%]",
                        min=-50.0,
                        max=50.0,
                        step=1.0,
                        initial_value=self._error_of(sc, key),
                        hint=f"The observer's {self.model.section}.{name}, this much off the plant's, from now on",
                    )
                    h.on_update(self._on_model_error(key))
                    self.model_error[key] = h
        with gui.add_folder("Observer variants", expand_by_default=False):
            gui.add_markdown(
                "Up to three more observers on the same plant and measurements, drawn beside the "
                "main one in the θ̂ and error plots."
            )
            self.variants_md = gui.add_markdown("")
            self.variant_name = gui.add_text(
                "Name", initial_value="", hint="Letters, digits, spaces, - _ × ÷ = . , + %"
            )
            self.add_variant_btn = gui.add_button(
                "Add a variant with these gains",
                icon=viser.Icon.PLUS,
                hint="The main observer's gains as they are now; then change the main one's to compare",
            )
            self.add_variant_btn.on_click(lambda e: self.variant_action("add"))
            self.preset_btns = gui.add_button_group(
                "Add a preset", tuple(PRESETS), hint="A variant with the main observer's gains, one of them changed"
            )
            self.preset_btns.on_click(lambda e: self.add_preset(e.target.value))
            self.variant_dd = gui.add_dropdown("Variant", ("–",))
            self.variant_dd.on_update(lambda e: self._show_variant(self.live.latest.scenario))
            self.variant_btns = gui.add_button_group("Variant action", VARIANT_ACTIONS)
            self.variant_btns.on_click(lambda e: self.variant_action(e.target.value))
            # the chosen variant's own gains, edited in place (the others and the main keep theirs)
            self.variant_gain = {
                g: gui.add_number(label, initial_value=1.0, min=lo, max=hi, step=1e-6, disabled=True)
                for g, (label, lo, hi) in VARIANT_BOXES.items()
            }
            for g, h in self.variant_gain.items():
                h.on_update(self._on_variant_gain(g))
        ctl, self.input = self.model.controls, self.model.inputs.names()[0]  # the first input's signal
        with gui.add_folder(ctl.input_folder):
            st = getattr(sc.steering, self.input)
            unit = f" [{ctl.input_unit}]" if ctl.input_unit else ""
            self.steer_type = gui.add_dropdown("Signal", STEERING_TYPES, initial_value=_steer_type(st))
            (a0, a1, da), (w0, w1, dw), (o0, o1, do) = ctl.amplitude, ctl.omega, ctl.offset
            self.steer_amp = gui.add_slider(
                f"Amplitude{unit}",
                min=a0,
                max=a1,
                step=da,
                initial_value=float(np.clip(st.amplitude[0] if st.amplitude else a1 / 3, a0, a1)),
            )
            self.steer_omega = gui.add_slider(
                "ω [rad/s]",
                min=w0,
                max=w1,
                step=dw,
                initial_value=float(np.clip(st.omega[0] if st.omega else 2.0, w0, w1)),
            )
            self.steer_offset = gui.add_slider(
                ctl.offset_label,
                min=o0,
                max=o1,
                step=do,
                initial_value=float(np.clip(st.offset, o0, o1)),
                hint=ctl.offset_hint,
            )
            for h in (self.steer_type, self.steer_amp, self.steer_omega, self.steer_offset):
                h.on_update(self._on_steering)
        with gui.add_folder("Sensors"):
            self.noise1 = gui.add_slider(
                "Y1 noise σ [m/s]",
                min=0.0,
                max=0.5,
                step=0.005,
                initial_value=float(np.clip(sc.sensors.noise_Y1[0], 0, 0.5)),
            )
            self.noise1.on_update(self._on_simple("sensors.noise_Y1", pair=True))
            self.noise2 = gui.add_slider(
                "Y2 noise σ [m/s²]",
                min=0.0,
                max=200.0,
                step=1.0,
                initial_value=float(np.clip(sc.sensors.noise_Y2[0], 0, 200)),
            )
            self.noise2.on_update(self._on_simple("sensors.noise_Y2", pair=True))
        with gui.add_folder("Discretisation (restarts)"):
            nu = sc.numerics
            self.scheme = gui.add_dropdown(
                "Scheme",
                ("characteristics", "upwind"),
                initial_value=nu.scheme,
                hint="characteristics: 2nd order (default); upwind: the paper's, 1st order",
            )
            self.segments = gui.add_dropdown(
                "Segments",
                SEGMENTS,
                initial_value=_closest(SEGMENTS, nu.segments_per_step),
                visible=nu.scheme == "characteristics",
            )
            self.dxi = gui.add_dropdown(
                "Upwind Δξ", DXI, initial_value=_closest(DXI, nu.dxi), visible=nu.scheme == "upwind"
            )
            for h in (self.scheme, self.segments, self.dxi):
                h.on_update(self._on_numerics)

    def _build_record(self, gui) -> None:
        self.record_cb = gui.add_checkbox(
            "Record to .rrd", initial_value=False, hint="Logs the live run with every slider change as an event"
        )
        self.record_cb.on_update(self._on_record)
        self.record_md = gui.add_markdown("Not recording.")
        self.rrd_btn = gui.add_button(
            "Download .rrd", icon=viser.Icon.DOWNLOAD, hint="Ends the recording in progress and downloads it"
        )
        self.rrd_btn.on_click(self._on_download_rrd)
        self.upload = gui.add_upload_button("Open .rrd for playback", icon=viser.Icon.UPLOAD, mime_type="*/*")
        self.upload.on_upload(self._on_upload)
        self.log_upload = gui.add_upload_button(
            "Open a measurement log (.csv, .rrd)",
            icon=viser.Icon.UPLOAD,
            mime_type="*/*",
            hint="Run the observer on logged δ, Y1 and Y2 instead of the simulated plant (docs/logs.md)",
        )
        self.log_upload.on_upload(self._on_log_upload)

    def _build_playback(self, gui) -> None:
        self.pb_folder = gui.add_folder("Playback", visible=False)
        with self.pb_folder:
            self.pb_md = gui.add_markdown("")
            self.pb_back = gui.add_button("Back to live mode", color="red", icon=viser.Icon.ARROW_BACK_UP)
            self.pb_back.on_click(self._on_back_to_live)
            self.pb_buttons = gui.add_button_group("Playback control", ("Play", "Pause"))
            self.pb_buttons.on_click(self._on_pb_buttons)
            self.pb_time = gui.add_slider("Time [s]", min=0.0, max=10.0, step=0.01, initial_value=0.0)
            self.pb_time.on_update(self._on_pb_seek)
            self.pb_speed = LogSlider(gui, "Speed", 0.05, 10.0, 1.0, "Playback speed", suffix="×")
            self.pb_speed.on_change(self._on_pb_speed)

    def _build_log(self, gui) -> None:
        self.log_folder = gui.add_folder("Measurement log", visible=False)
        with self.log_folder:
            self.log_time = gui.add_slider(
                "Log time [s]",
                min=0.0,
                max=1.0,
                step=0.01,
                initial_value=0.0,
                hint="Go to this time of the log: the observer steps on from its last checkpoint before it, flat out",
            )
            self.log_time.on_update(self._on_log_seek)
            self.log_from = gui.add_dropdown(
                "Gain edits apply",
                EDITS_FROM,
                initial_value=EDITS_FROM[0],
                hint="from now: the observer goes on with the new gains; from the "
                "log's start: it runs the log again with them",
            )
            self.log_from.on_update(self._on_log_from)
            self.log_edits_md = gui.add_markdown("")
            self.forget_btn = gui.add_button(
                "Forget edits after t",
                icon=viser.Icon.ERASER,
                color="gray",
                hint="Drop the edits of this log that lie after the current time: the run goes on "
                "with the settings in force now",
            )
            self.forget_btn.on_click(lambda e: self.live.forget_edits())
            self.log_back = gui.add_button("Back to the simulated plant", color="red", icon=viser.Icon.ARROW_BACK_UP)
            self.log_back.on_click(lambda e: self.live.open_log(None))

    # the six charts (built in ``_build``), under the names the tests and the bench use
    p_theta = property(lambda self: self.plots.theta)
    p_state = property(lambda self: self.plots.state)
    p_err = property(lambda self: self.plots.err)
    p_pe = property(lambda self: self.plots.pe)
    p_y = property(lambda self: self.plots.y)
    p_prof = property(lambda self: self.plots.prof)
    p_measured = property(lambda self: self.plots.measured)  # on a log: Y against Ŷ (p_y: the innovation)

    # --- callbacks: enqueue only ---------------------------------------------------------
    def _on_scenario(self, event) -> None:
        if event.client is None:
            return
        name = self.scenario_dd.value
        try:
            sc = load(resolve(name)) if name in bundled() else self.live.loaded
            same_model(sc, self.model)
        except ScenarioError as e:
            notify(event.client, "Cannot load scenario", str(e), "red")
            return
        self.live.load(sc, name)

    def _on_run_buttons(self, event) -> None:
        v = event.target.value
        {"Run": self.live.run, "Pause": self.live.pause, "Step": self.live.step_once}[v]()

    def _on_speed(self, event) -> None:
        if event.client is not None:
            self.live.set_speed(self.speed.value)

    def _on_window(self, event) -> None:
        if event.client is None:
            return
        self.live.set_window(self.window.value)
        pb = self.playback
        if pb is not None:
            pb.set_window(self.window.value)

    def _on_theta(self, i: int):
        def cb(event) -> None:
            if event.client is None:
                return
            self._theta_touched[i] = time.perf_counter()
            self.live.edit(f"friction.theta_{i + 1}", float(self.theta[i].value))

        return cb

    def jump_now(self) -> None:
        """θ to the scenario's other level (``_jump_target``) from now on; the sliders follow."""
        snap = self.live.latest
        target = self._jump_target(snap)
        now = time.perf_counter()
        for i in range(len(target)):
            self._theta_touched[i] = now
            self.theta[i].value = self._in_theta_range(target[i])
            self.live.edit(f"friction.theta_{i + 1}", float(target[i]))

    def _in_theta_range(self, theta: float) -> float:
        """``theta`` as a friction slider can show it (within its range)."""
        lo, hi, _ = self.model.controls.theta
        return float(np.clip(theta, lo, hi))

    @staticmethod
    def _jump_target(snap: Snapshot) -> np.ndarray:
        """Between the scenario's first and last θ levels (halving θ if it has one)."""
        steps = snap.scenario.friction.schedules
        a, b = np.array([s[0][1] for s in steps]), np.array([s[-1][1] for s in steps])
        if np.allclose(a, b):
            b = a / 2
        now = snap.values("theta")
        return b if np.abs(now - a).sum() <= np.abs(now - b).sum() else a

    def _on_log(self, sl: LogSlider, key: str, pair: bool = False):
        def cb(event) -> None:
            if event.client is None:
                return
            v = sl.value
            self.live.edit(key, [v, v] if pair else v)

        return cb

    def _on_simple(self, key: str, pair: bool = False):
        def cb(event) -> None:
            if event.client is None:
                return
            v = float(event.target.value)
            self.live.edit(key, [v, v] if pair else v)

        return cb

    @staticmethod
    def _error_of(sc: Scenario, key: str) -> float:
        """The scenario's observer model error ``key`` in %, on the slider's range."""
        return float(np.clip(round(100.0 * model_error(sc, key), 6), -50.0, 50.0))

    def _on_model_error(self, key: str):
        def cb(event) -> None:
            if event.client is None:
                return
            sc = self.live.scenario
            try:  # the observer's value: the plant's × (1 + error), as a sweep's key sets it
                value = apply_variation(sc, {key: float(event.target.value) / 100.0}).value(varied_key(key))
            except ScenarioError as e:
                notify(event.client, "Not applied", str(e), "yellow")
                return
            self.live.edit(varied_key(key), list(value) if isinstance(value, tuple) else value)

        return cb

    def _on_steering(self, event) -> None:
        if event.client is None:
            return
        kind, A, w = self.steer_type.value, float(self.steer_amp.value), float(self.steer_omega.value)
        offset = float(self.steer_offset.value)
        own = kind == STEERING_TYPES[3]
        self.steer_amp.disabled = self.steer_omega.disabled = own or kind == STEERING_TYPES[2]
        if own:  # the loaded scenario's signal (lane change, chirp, table, ...) plus the manual angle
            value = _plain(dataclasses.replace(getattr(self.live.loaded.steering, self.input), offset=offset))
        elif kind == STEERING_TYPES[0]:
            value = {"kind": "sines", "amplitude": [A, A / 5], "omega": [w, 2 * w], "offset": offset}
        elif kind == STEERING_TYPES[1]:
            value = {"kind": "sines", "amplitude": [A], "omega": [w], "offset": offset}
        else:
            value = {"kind": "sines", "amplitude": [], "omega": [], "offset": offset}
        self.live.edit(f"steering.{self.input}", value)

    def _on_numerics(self, event) -> None:
        scheme = self.scheme.value
        self.segments.visible = scheme == "characteristics"
        self.dxi.visible = scheme == "upwind"
        if event.client is None:
            return
        sc = self.live.latest.scenario
        # dt: the loaded scenario's own for its own scheme, else what keeps its time
        # grid (and, for upwind, the core's CFL limit): dashboard/numerics.py
        new = switched_numerics(
            scheme,
            sc.numerics,
            self.live.loaded.numerics,
            segments=int(self.segments.value),
            dxi=float(self.dxi.value),
            Lambda_max=lambda_max(sc),
        )
        self.live.edit("numerics", new)

    def variant_action(self, action: str) -> None:
        """Add a variant with the main observer's gains, or rename, remove or make main
        the one chosen: one edit of ``observer.variant`` (the controls follow; a variant
        more or fewer restarts the run)."""
        ob = self.live.latest.scenario.observer
        gains = {g: (_plain_value(v)) for g in GAINS if (v := getattr(ob, g)) is not None}
        variants = [_plain(v) for v in ob.variant]
        names = [v.name for v in ob.variant]
        typed = str(self.variant_name.value).strip()
        chosen = names.index(self.variant_dd.value) if self.variant_dd.value in names else None
        if action == "add":
            if len(variants) == MAX_VARIANTS:
                self.live.notices.put(
                    ("Not added", f"at most {MAX_VARIANTS} variants beside the main observer", "yellow")
                )
                return
            variants.append({"name": typed or f"variant {len(variants) + 1}", **gains})
        elif chosen is None:
            return
        elif action == "Rename":
            variants[chosen]["name"] = typed
        elif action == "Remove":
            del variants[chosen]
        elif action == "Make main":  # the chosen one's gains to the main observer, which takes its place
            mine = ob.of(ob.variant[chosen])
            variants[chosen] = {"name": "previous main", **gains}
            for g in GAINS:
                if (v := getattr(mine, g)) is not None:
                    self.live.edit(f"observer.{g}", _plain_value(v), follow=True)
        self.live.edit("observer.variant", variants, follow=True)

    def add_preset(self, preset: str) -> None:
        """A variant named ``preset``: the main observer's gains, one scaled (``PRESETS``)."""
        ob = self.live.latest.scenario.observer
        if len(ob.variant) == MAX_VARIANTS:
            self.live.notices.put(("Not added", f"at most {MAX_VARIANTS} variants beside the main observer", "yellow"))
            return
        gain, factor = PRESETS[preset]
        value = getattr(ob, gain)
        scaled = [factor * x for x in value] if isinstance(value, tuple) else factor * value
        names = {v.name for v in ob.variant}
        name = next(n for n in (preset, *(f"{preset} ({k})" for k in range(2, 9))) if n not in names)
        self.live.edit("observer.variant", [*map(_plain, ob.variant), {"name": name, gain: scaled}], follow=True)

    def _on_variant_gain(self, gain: str):
        def cb(event) -> None:
            if event.client is None:
                return
            ob = self.live.latest.scenario.observer
            names = [v.name for v in ob.variant]
            if self.variant_dd.value not in names:
                return
            variants = [_plain(v) for v in ob.variant]
            v = float(event.target.value)
            variants[names.index(self.variant_dd.value)][gain] = [v] * self.live.layout.nz if gain == "Gamma" else v
            self.live.edit("observer.variant", variants, follow=True)

        return cb

    def _show_variant(self, sc: Scenario) -> None:
        """The chosen variant's gain boxes: its own gains, as it runs (``Observer.of``)."""
        ob = sc.observer
        chosen = next((v for v in ob.variant if v.name == self.variant_dd.value), None)
        mine = ob.of(chosen) if chosen is not None else None
        for g, h in self.variant_gain.items():
            h.disabled = mine is None
            if mine is not None:
                value = getattr(mine, g)
                h.value = float(value[0] if isinstance(value, tuple) else value)

    def _on_record(self, event) -> None:
        if event.client is not None:
            self.live.record(bool(self.record_cb.value))

    def pin_now(self) -> None:
        """Pin the run on show: the live run since its t = 0, or the recording so far."""
        pb, snap = self.playback, self._snapshot()
        if snap is None:
            return
        self._pin = pin_of(*(pb.pin_rows(snap.t) if pb is not None else self.live.request(LiveRun.pin_rows)), snap)
        self._show_pin_controls(True)

    def compute_table(self) -> threading.Thread | None:
        """The comparison table (``dashboard.compare``), computed in a thread of its own
        (the runs of the observers) and shown when done; the thread, or None if one runs."""
        if self._table_thread is not None and self._table_thread.is_alive():
            return None
        scenario, pin = self.live.scenario, self._pin

        def work() -> None:
            self.table_btn.disabled = True
            self.table_md.content = (
                f"Running {1 + len(scenario.observer.variant)} observer(s) to t = {scenario.run.duration:g} s…"
            )
            try:
                rows = compare.observer_rows(scenario) + ([compare.pin_row(pin)] if pin is not None else [])
            except Exception as e:  # a diverging variant, a scenario that cannot batch: said, the server goes on
                self.table_md.content = f"⚠ Not computed: {html.escape(f'{type(e).__name__}: {e}')}"
                return
            finally:
                self.table_btn.disabled = False
            self.table = compare.table(rows)
            colours = dict(zip((v.name for v in scenario.observer.variant), map(readouts.hex_colour, VARIANTS)))
            self.table_md.content = compare.markdown(self.table, colours)
            self.table_csv_btn.disabled = False

        self._table_thread = threading.Thread(target=work, name="rollobs-table", daemon=True)
        self._table_thread.start()
        return self._table_thread

    def _on_table_csv(self, event) -> None:
        if event.client is not None and self.table:
            event.client.send_file_download(
                "rollobs-comparison.csv", compare.csv_bytes(self.table), save_immediately=True
            )

    def _on_compare(self, event) -> None:
        self.pin_now()
        self.live.restart()

    def _on_unpin(self, event) -> None:
        self.unpin()

    def unpin(self) -> None:
        """Clear the pin, if any."""
        if self._pin is not None:
            self._pin = None
            self._show_pin_controls(False)

    def set_window(self, seconds: float) -> None:
        """The plot window, as its slider would set it (the slider follows)."""
        seconds = float(np.clip(seconds, self.window.min, self.window.max))
        self.window.value = seconds
        self.live.set_window(seconds)

    def _show_pin_controls(self, pinned: bool) -> None:
        for h in (self.unpin_btn, self.align_dd, self.pin_md):
            h.visible = pinned
        self.pin_css.content = "" if pinned else UNPINNED_CSS
        self._redraw()

    def _redraw(self) -> None:
        """Send the snapshot on show again (the pin or its alignment changed)."""
        self._shown = None
        self._text_at = 0.0

    def _on_reset_view(self, event) -> None:
        if event.client is not None and self.model.scene is not None:
            cam = event.client.camera
            with event.client.atomic():
                cam.position, cam.look_at, cam.up_direction = self.model.scene.camera

    def _on_save(self, event) -> None:
        snap = self._snapshot()
        if snap is None or snap.scenario is None:
            return
        text = (
            f"# settings saved from the rollobs dashboard at t = {snap.t:.3f} s of a {snap.scenario_name} run\n"
            + snap.scenario.dumps()
        )
        event.client.send_file_download(f"{snap.scenario_name}-settings.toml", text.encode(), save_immediately=True)

    def _on_csv(self, event) -> None:
        name, data = self.window_csv()
        event.client.send_file_download(name, data, save_immediately=True)

    def window_csv(self) -> tuple[str, bytes]:
        """*Download CSV (window)*: its file name and bytes. The plot window's rows at full
        rate, the columns this run has; live, each observer variant's own suffixed
        ``__<name>`` (as ``rollobs run --export``), and the pin's, if any, ``pinned_…``."""
        pb = self.playback
        if pb is not None:
            snap = pb.snapshot()
            t = pb.t_all
            rows = pb.table[(t > snap.t - snap.window_seconds) & (t <= snap.t)]
            cols = pb.layout.columns
        else:
            cols, rows = self.live.request(lambda r: r.window_table())
        cols, rows = self._with_pin(snap if pb is not None else self.live.latest, cols, rows)
        keep = ~np.all(np.isnan(rows), axis=0) if len(rows) else np.ones(len(cols), bool)  # what this run has
        cols, rows = tuple(c for c, k in zip(cols, keep) if k), rows[:, keep]
        return "rollobs-window.csv", csv_bytes(cols, rows)

    def _with_pin(self, snap: Snapshot, cols: tuple[str, ...], rows: np.ndarray) -> tuple[tuple[str, ...], np.ndarray]:
        """The CSV's columns with the pin's, if any, prefixed ``pinned_``: its series at the
        window's times as drawn (moved by its alignment), empty outside its time range."""
        pin = self._pin
        if pin is None or len(rows) == 0 or len(pin.t) < 2:
            return cols, rows
        shift, _ = pin.shift(snap, str(self.align_dd.value))
        t, tp = rows[:, 0], pin.t + shift
        inside = (t >= tp[0]) & (t <= tp[-1])
        pinned = pin.layout.pin_columns
        extra = [np.where(inside, np.interp(t, tp, pin.rows[:, i]), np.nan) for i in range(1, len(pinned))]
        return (*cols, *(f"pinned_{c}" for c in pinned[1:])), np.column_stack([rows, *extra])

    def _on_download_rrd(self, event) -> None:
        if self.live.latest.mode == "log":  # its re-estimation, as `estimate --rrd` records it
            snap = self.live.latest
            path = self._tmp / f"{Path(snap.log).stem}-estimate-{time.strftime('%Y%m%d-%H%M%S')}.rrd"
            try:
                self.live.record_log(path)
            except Exception as e:  # the server lives on
                notify(event.client, "Not recorded", f"{type(e).__name__}: {e}", "red")
                return
            event.client.send_file_download(path.name, path.read_bytes(), save_immediately=True)
            return
        path = self.live.finish_recording()
        self.record_cb.value = False
        if path is None or not Path(path).exists():
            notify(event.client, "Nothing recorded yet", "Tick “Record to .rrd” first.", "yellow")
            return
        event.client.send_file_download(Path(path).name, Path(path).read_bytes(), save_immediately=True)

    def _on_upload(self, event) -> None:
        f = self.upload.value
        try:
            self.open_recording(f.content, f.name)
            if self.playback.traj.status == "truncated":  # replayed as far as it goes
                notify(event.client, "Recording cut short", f"{f.name}: {self.playback.traj.message}", "yellow")
        except RecordingError as e:
            notify(event.client, "Cannot open this file", str(e), "red")
        except Exception as e:  # a bad file must never take the server down
            notify(event.client, "Cannot open this file", f"{type(e).__name__}: {e}", "red")

    def open_recording(self, content: bytes, name: str) -> None:
        """Switch to playback of an .rrd file's content; ``RecordingError`` (one line) if
        it is not a readable recording."""
        if len(content) > self.max_upload:
            raise RecordingError(
                f"{name}: {len(content) / 2**20:.0f} MB is over the {self.max_upload / 2**20:.0f} MB limit"
            )
        if not name.lower().endswith(".rrd"):
            raise RecordingError(f"{name}: not an .rrd file")
        traj = self._read_upload(content, name, lambda path: read_traj(path, name), RecordingError)
        same_model_traj(traj, name, self.model)
        files.refuse_in_upload(getattr(traj, "scenario", None), name, RecordingError)  # no model file's code
        self.play(traj, name)

    def _read_upload(self, content: bytes, name: str, read: Callable[[Path], Any], error: type[Exception]):
        """``read(path)`` of an upload's content, written to a temporary file for it;
        an ``error`` it raises names the user's file, never the server's temporary path."""
        path = self._tmp / f"upload-{time.time_ns()}{Path(name).suffix}"
        path.write_bytes(content)
        try:
            return read(path)
        except error as e:
            raise error(str(e).replace(str(path), name)) from None
        finally:
            path.unlink(missing_ok=True)

    def play(self, traj, name: str) -> None:
        """Play a recording back on this page (the live run pauses)."""
        self.live.pause()
        pb = Playback(traj, name, window=float(self.window.value))
        self.pb_time.max = max(pb.t1, pb.t0 + 0.01)
        self.pb_time.min = pb.t0
        self.playback = pb

    def _on_log_upload(self, event) -> None:
        f = self.log_upload.value
        try:
            log = self.open_log(f.content, f.name)
        except LogError as e:
            notify(event.client, "Cannot open this log", str(e), "red")
            return
        except Exception as e:  # a bad file must never take the server down
            notify(event.client, "Cannot open this log", f"{type(e).__name__}: {e}", "red")
            return
        for line in log.notes:
            notify(event.client, "Log read with gaps", line, "yellow")

    def open_log(self, content: bytes, name: str):
        """Run the observer on a measurement log's content (playback, if on, ends); the
        ``io.logs.Log``, or ``LogError`` (one line) if it is not a readable log."""
        if len(content) > self.max_upload:
            raise LogError(f"{name}: {len(content) / 2**20:.0f} MB is over the {self.max_upload / 2**20:.0f} MB limit")
        if name.lower().endswith(".rrd"):  # a recording's δ, Y1, Y2 (Rerun reads files)

            def read(path: Path):  # named as the user's file
                log = read_log(path)
                return dataclasses.replace(
                    log, path=Path(name), notes=tuple(n.replace(str(path), name) for n in log.notes)
                )

            log = self._read_upload(content, name, read, LogError)
        else:
            log = parse_log(content, name)
        self.playback = None
        self.live.open_log(log)
        return log

    def _on_log_seek(self, event) -> None:
        if event.client is not None:
            self.live.seek(float(self.log_time.value))

    def _on_log_from(self, event) -> None:
        if event.client is not None:
            self.live.set_from_start(self.log_from.value == EDITS_FROM[1])

    def _on_back_to_live(self, event) -> None:
        self.playback = None

    def _on_pb_buttons(self, event) -> None:
        pb = self.playback
        if pb is not None:
            (pb.play if event.target.value == "Play" else pb.pause)()

    def _on_pb_seek(self, event) -> None:
        pb = self.playback
        if pb is not None and event.client is not None:
            pb.seek(float(self.pb_time.value))

    def _on_pb_speed(self, event) -> None:
        pb = self.playback
        if pb is not None and event.client is not None:
            pb.set_speed(self.pb_speed.value)

    def show(self, snap: Snapshot) -> None:
        """Push one snapshot to the page (UI thread only)."""
        if snap.mode != self._shown_mode and self.controls_on:
            self._switch_mode(snap.mode)
        now = time.perf_counter()
        # text is re-rendered by every browser at each change: while time runs, TEXT_HZ is
        # enough to read it; a pause, a divergence or a reset shows at once
        text = not snap.running or now - self._text_at >= 1.0 / TEXT_HZ
        if text:
            self._text_at = now
            self._md(self.status_md, readouts.status(snap, controls=self.controls_on))
            self._md(self.readout_md, readouts.readouts(snap))
            if self.lecture:  # (the 3D view's key: the checkbox's hint, for room)
                self._md(self.lecture_tab.readout_md, readouts.readouts(snap, key=False))
                self.lecture_tab.show(snap)
            if self.room_md.visible:
                self._md(self.room_md, self.dash.classroom.line())
            if not self.controls_on:  # (a presenter's page: ``_sync_controls``)
                said = readouts.log_line(snap) if snap.mode == "log" else _description(snap.scenario)
                self._md(self.scenario_md, said)
        pin = self._pin
        shift, how = pin.shift(snap, str(self.align_dd.value)) if pin is not None else (0.0, "")
        self.plots.update(snap, pin, shift)
        if text and pin is not None:
            self._md(self.pin_md, f"Pinned (faint traces): {html.escape(pin.label)}. Aligned {how}.")
        if self.scene is not None:
            self.scene.update(snap)
        if not self.controls_on:
            return
        if snap.mode != "playback":
            self._sync_controls(snap)
            if not self.full:
                return
            self._md(self.record_md, readouts.recording(snap))
            if snap.mode == "log":
                self._md(self.log_edits_md, readouts.log_edits(snap))
                if self.log_time.max != snap.t_end:
                    self.log_time.max = snap.t_end
                self.log_time.value = round(snap.t, 2)
                self.log_from.value = EDITS_FROM[snap.from_start]
        else:
            pb = self.playback
            self.pb_time.value = round(snap.t, 2)
            if pb is not None and text:
                cut = pb.traj.message if pb.traj.status == "truncated" else None
                self._md(self.pb_md, readouts.playback(snap, pb.name, pb.t0, pb.t1, cut))

    def _switch_mode(self, mode: str) -> None:
        live, on_log = mode != "playback", mode == "log"
        if self.full:
            self.pb_folder.visible = not live
            self.log_folder.visible = on_log
            self.record_cb.disabled = mode != "live"
        self.tabs.visible = True
        self.run_buttons.visible = live  # (viser button groups cannot be disabled)
        for h in (self.scenario_dd, self.reset_btn, self.restart_btn, self.compare_btn, self.speed.handle):
            h.disabled = not live
        # a log holds what the plant did: its friction, steering and sensors are not ours to set
        for h in (
            *self.theta,
            self.jump_btn,
            self.steer_type,
            self.steer_amp,
            self.steer_omega,
            self.steer_offset,
            self.noise1,
            self.noise2,
        ):
            h.disabled = on_log
        self._shown_mode = mode
        self._synced = None

    def _md(self, handle, text: str) -> None:
        key = id(handle)
        if self._md_cache.get(key) != text:
            self._md_cache[key] = text
            handle.content = text

    def _sync_controls(self, snap: Snapshot) -> None:
        """Controls follow the run's scenario after a reset, restart, switch or a
        rejected change, and the θ sliders follow scheduled friction jumps."""
        token = (snap.run_id, snap.scenario_name, self.live.rejections, snap.follows)
        sc = snap.scenario
        if token != self._synced:
            self._synced = token
            if self.scenario_dd.value != snap.scenario_name and snap.scenario_name in self.scenario_dd.options:
                self.scenario_dd.value = snap.scenario_name
            self.scenario_md.content = readouts.log_line(snap) if snap.mode == "log" else _description(sc)
            ob = sc.observer
            self.q.show(ob.q)
            self.rho.show(ob.rho)
            self.psi.show(ob.psi)
            self.gamma.show(ob.Gamma[0])
            self.vx_ratio.value = float(np.clip(ob.vx_hat_ratio, 0.5, 1.5))
            for key, h in self.model_error.items():
                h.value = self._error_of(sc, key)
            st, ctl = getattr(sc.steering, self.input), self.model.controls
            self.steer_type.value = _steer_type(st)
            if st.amplitude:
                self.steer_amp.value = float(np.clip(st.amplitude[0], *ctl.amplitude[:2]))
                self.steer_omega.value = float(np.clip(st.omega[0], *ctl.omega[:2]))
            self.steer_offset.value = float(np.clip(st.offset, *ctl.offset[:2]))
            self.noise1.value = float(np.clip(sc.sensors.noise_Y1[0], 0, 0.5))
            self.noise2.value = float(np.clip(sc.sensors.noise_Y2[0], 0, 200))
            nu = sc.numerics
            self.scheme.value = nu.scheme
            self.segments.value = _closest(SEGMENTS, nu.segments_per_step)
            self.dxi.value = _closest(DXI, nu.dxi)
            self.segments.visible = nu.scheme == "characteristics"
            self.dxi.visible = nu.scheme == "upwind"
            if self.full:
                self.record_cb.value = snap.recording is not None
            self._theta_shown = None
            self._sync_variants(sc)
        theta = snap.values("theta")
        if self._theta_shown is None or not np.array_equal(theta, self._theta_shown):
            now = time.perf_counter()
            for i in range(len(theta)):
                if now - self._theta_touched[i] > 1.0 and abs(self.theta[i].value - theta[i]) > 1e-9:
                    self.theta[i].value = self._in_theta_range(theta[i])
            self._theta_shown = theta
        target = self._jump_target(snap)
        label = f"Friction jump now → θ = [{', '.join(f'{v:.2f}' for v in target)}]"
        if self.jump_btn.label != label:
            self.jump_btn.label = label

    def _sync_variants(self, sc: Scenario) -> None:
        """The Observer variants folder from the scenario's variants."""
        ob = sc.observer
        names = tuple(v.name for v in ob.variant)
        self.variant_dd.options = names or ("–",)
        self._show_variant(sc)
        rows = []
        for v, colour in zip(ob.variant, VARIANTS):
            set_ = ", ".join(
                "L1 explicit" if g == "L1" else f"{g} = {readouts.fmt(x[0] if isinstance(x, tuple) else x)}"
                for g in GAINS
                if (x := getattr(v, g)) is not None
            )
            if v.model is not None:  # its own model error (docs/model-error.md)
                own = ", ".join(f"{k} = {readouts.value_text(x)}" for k, x in to_dict(v.model).items())
                set_ = f"{set_}; its model: {own}" if set_ else f"its model: {own}"
            rows.append(
                f"- <span style='color:{readouts.hex_colour(colour)}'>**{html.escape(v.name)}**</span>: "
                f"{html.escape(set_) or 'the main gains'}"
            )
        self.variants_md.content = "\n".join(rows) or "No variants: the main observer alone."


# --- helpers ---------------------------------------------------------------------------
def _description(sc: Scenario) -> str:
    """The scenario's one-line description, under the scenario list."""
    return f"<small>{html.escape(sc.meta.description)}</small>" if sc.meta.description else ""


def _steer_type(st) -> str:
    if st.kind != "sines":
        return STEERING_TYPES[3]
    n = len(st.amplitude)
    return (
        STEERING_TYPES[0]
        if n == 2
        else STEERING_TYPES[1]
        if n == 1
        else STEERING_TYPES[2]
        if n == 0
        else STEERING_TYPES[3]
    )


def _plain(obj) -> dict:
    """A dataclass as plain TOML-able values (for an event that re-simulates)."""
    return to_dict(obj)


def _plain_value(v):
    """A scenario value as plain data for an edit: tuples as lists."""
    return [_plain_value(x) for x in v] if isinstance(v, tuple) else v


def _closest(options: tuple[str, ...], value: float) -> str:
    return min(options, key=lambda o: abs(float(o) - value))
