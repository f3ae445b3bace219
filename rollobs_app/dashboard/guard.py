"""What a browser sends is checked before viser or a callback acts on it.

viser 1.1 trusts the client: its ``GuiUpdateMessage`` handler casts the value with the
handle's type and stores it (no range check: θ1 = 1e9 or NaN goes straight through),
``setattr``s any other key it is sent (``update_cb``, ``removed``, ``props``: a client
could unhook the server's callbacks), and an upload buffers whatever parts arrive,
whatever size the client announced. ``install`` puts a sanitiser in front of
viser's own handlers (same task, same message object, run first):

* only ``value`` is accepted, and only for a visible, enabled input: sliders and
  number inputs take a finite real number, clamped to the handle's own range (which
  only the server sets); dropdowns and button groups take one of their options;
  checkboxes a bool; buttons ``True``; upload buttons nothing (files come as
  transfers). Anything else is refused: the message is dropped before viser sees it.
* an upload stops being buffered as soon as its parts pass ``max_upload`` bytes,
  whatever size it announced.
* an upload's progress (``FileTransferPartAck``) goes to the page that uploads only
  (``acks_to_uploader``); viser 1.1 sends it to every page.

viser runs ``def`` callbacks on a pool of 32 threads, and a callback reads the control's
value when it runs, not the value its message carried: two quick updates can be read
and enqueued in the opposite order, so the run ends on the older value.
``serialize_callbacks`` gives each callback function a lock around its whole call:
its reads of the control then follow the order in which viser stored the values, and
the last call to run sees the last value (the final value wins).

Not a check, but here with viser's other internals: ``install`` also makes viser's cast
of each assigned property cheaper (``cast_props_by_kind``), the same casts decided once
per type hint, for the classroom's many pages.

Refusals are counted (``Guard.refused``, ``Guard.clamped``, ``Guard.uploads_cut``); the
first of each kind per control and browser is reported on stderr in one line (a
hostile client cannot flood the log).

This module is also the one place where the dashboard touches viser's internals
(names starting with ``_``): the small functions under "viser 1.1 internals" below,
each saying what it relies on and why. The rest of the dashboard uses viser's public
API and these functions only.
"""

from __future__ import annotations

import functools
import inspect
import math
import sys
import threading
from collections.abc import Callable
from typing import Any

import numpy as np
import numpy.typing as npt
import viser
from viser import _messages

Notify = Callable[[Any, str, str, str], None]  # (client, title, body, color)
MAX_TEXT = 100  # characters a text box may send (the typed gains need a dozen)


class Guard:
    def __init__(self, server: viser.ViserServer, max_upload: int, notify: Notify | None = None) -> None:
        self.server = server
        self.max_upload = max_upload
        self.notify = notify
        self.refused = 0  # GUI updates dropped
        self.clamped = 0  # slider values brought into range
        self.uploads_cut = 0  # transfers dropped once over the limit
        self._reported: set[str] = set()
        self._lock = threading.Lock()

    # --- GUI updates ------------------------------------------------------------------
    def gui_update(self, client_id, message: _messages.GuiUpdateMessage) -> None:
        uuid, updates = message.uuid, message.updates
        handle = self._handle(client_id, uuid) if isinstance(uuid, str) else None
        if handle is None:
            kind, reason = "unknown", "an unknown control"
        elif not isinstance(updates, dict) or set(updates) != {"value"}:
            kind = "properties"
            reason = f"properties {sorted(map(str, updates)) if isinstance(updates, dict) else updates!r:.60}"
        elif handle.disabled or not handle.visible:
            kind, reason = "disabled", "a disabled or hidden control"
        else:
            ok, value = self._clean(handle, updates["value"])
            if ok:
                updates["value"] = value
                return
            kind, reason = "value", f"value {updates['value']!r:.60}"
        with self._lock:
            self.refused += 1
        label = getattr(handle, "label", None)
        self._report(  # once per browser and kind: a hostile page cannot flood the log
            f"{client_id}/{label}: {kind}",
            f"refused browser {client_id}'s update" + (f" of {label!r}" if label else "") + f": {reason}",
        )
        message.uuid = ""  # viser's handler finds no such control and does nothing
        message.updates = {}

    def _handle(self, client_id, uuid: str):
        """The control ``uuid`` names: one of the shared page's, or one of the sender's own
        page's (``client.gui``: a classroom's). Another browser's own controls are not
        found: viser dispatches a browser's updates to its own page and the shared one."""
        handle = _input_handles(self.server.gui).get(uuid)
        if handle is None:
            client = self.server.get_clients().get(client_id)
            handle = _input_handles(client.gui).get(uuid) if client is not None else None
        return handle

    def _clean(self, handle, value) -> tuple[bool, Any]:
        if isinstance(handle, (viser.GuiSliderHandle, viser.GuiNumberHandle)):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                return False, None
            lo, hi = handle.min, handle.max
            clamped = min(max(value, lo if lo is not None else value), hi if hi is not None else value)
            if clamped != value:
                with self._lock:
                    self.clamped += 1
                self._report(
                    f"{handle.label}: clamp",
                    f"clamped a browser value of {handle.label!r} into [{lo:g}, {hi:g}]: {value!r:.30}",
                )
            return True, type(handle.value)(clamped)
        if isinstance(handle, (viser.GuiDropdownHandle, viser.GuiButtonGroupHandle)):
            return (True, value) if isinstance(value, str) and value in handle.options else (False, None)
        if isinstance(handle, viser.GuiCheckboxHandle):
            return (True, value) if isinstance(value, bool) else (False, None)
        if isinstance(handle, viser.GuiButtonHandle):
            return (True, True) if value is True else (False, None)
        if isinstance(handle, viser.GuiTextHandle):  # a typed gain: parsed where it is used
            return (True, value) if isinstance(value, str) and len(value) <= MAX_TEXT else (False, None)
        return False, None  # uploads (and any input kind this dashboard does not use)

    # --- uploads ------------------------------------------------------------------------
    def upload_part(self, client_id, message: _messages.FileTransferPart) -> None:
        states = _upload_states(self.server)
        state = states.get(message.transfer_uuid)
        if state is None:
            return
        content = message.content if isinstance(message.content, (bytes, bytearray)) else b""
        if state["transferred_bytes"] + len(content) <= self.max_upload:
            return
        states.pop(message.transfer_uuid, None)
        message.transfer_uuid = ""  # viser's handler finds no transfer and drops the part
        with self._lock:
            self.uploads_cut += 1
        name = state.get("filename", "?")
        self._report(
            "upload over the limit",
            f"dropped the upload {name!r}: over the "
            f"{self.max_upload / 2**20:.0f} MB limit (it announced {state['total_bytes']} bytes)",
        )
        client = self.server.get_clients().get(client_id)
        if client is not None and self.notify is not None:
            self.notify(client, "Upload refused", f"{name}: over the {self.max_upload / 2**20:.0f} MB limit", "red")

    def _report(self, kind: str, line: str) -> None:
        with self._lock:
            if kind in self._reported:
                return
            self._reported.add(kind)
        print(f"rollobs dashboard: {line}", file=sys.stderr)


def serialize_callbacks(gui) -> int:
    """Wrap every ``def`` update callback registered so far on ``gui`` (the server's, or
    one browser's) in a lock of its own (one per function: the four steering controls
    share one callback, hence one lock). The number of callbacks wrapped."""
    locks: dict[tuple, threading.Lock] = {}
    n = 0
    for handle in list(_input_handles(gui).values()):
        callbacks = _update_callbacks(handle)
        wrapped = []
        for cb in callbacks:
            if inspect.iscoroutinefunction(cb) or getattr(cb, "_rollobs_serialized", False):
                wrapped.append(cb)
                continue
            key = (getattr(cb, "__func__", cb), id(getattr(cb, "__self__", None)))
            wrapped.append(_locked(cb, locks.setdefault(key, threading.Lock())))
            n += 1
        callbacks[:] = wrapped
    return n


def _locked(cb, lock: threading.Lock):
    def run(event):
        with lock:
            return cb(event)

    run._rollobs_serialized = True
    return run


def install(server: viser.ViserServer, max_upload: int, notify: Notify | None = None) -> Guard | None:
    """Put the guard in front of viser's handlers and serialise the callbacks
    registered so far (call it once the page is built); None if this viser has no
    such internals (then viser's own handling applies)."""
    guard = Guard(server, max_upload, notify)
    cast_props_by_kind()
    try:
        handlers = _incoming_handlers(server)
        _input_handles(server.gui)
        _upload_states(server)
    except AttributeError:
        return None
    handlers.setdefault(_messages.GuiUpdateMessage, []).insert(0, guard.gui_update)
    handlers.setdefault(_messages.FileTransferPart, []).insert(0, guard.upload_part)
    acks_to_uploader(server)
    serialize_callbacks(server.gui)
    return guard


# --- viser 1.1 internals ------------------------------------------------------------------
# Everything below reaches past viser's public API; each function names what it relies
# on. They raise AttributeError (or ImportError) where a viser lacks it.

# viser 1.1's keyboard camera (client/src/CameraControls.tsx) listens for W A S D Q E and
# the arrows on ``document``, skipping only INPUT, TEXTAREA and SELECT targets: the arrow
# keys on a focused slider (a div with role="slider") or button also turned the camera.
# This page snippet stops those keys at <body> when they come from anything but the page
# itself or the 3D canvas: React, whose root is inside <body>, has handled them by then,
# and ``document`` never sees them. viser renders HTML with innerHTML, where a <script>
# does not run; an image that fails to load runs its onerror, once per page.
_CAMERA_KEYS = ("KeyW", "KeyA", "KeyS", "KeyD", "KeyQ", "KeyE", "ArrowUp", "ArrowDown", "ArrowLeft", "ArrowRight")
KEYS_STAY_IN_CONTROLS = (
    '<img alt="" src="data:," style="display:none" onerror="if (!window.__rollobsKeys) { window.__rollobsKeys = 1; '
    f"const keys = new Set({list(_CAMERA_KEYS)!r}); "
    "document.body.addEventListener('keydown', (e) => { const t = e.target; "
    "if (keys.has(e.code) && t !== document.body && !(t instanceof HTMLCanvasElement)) e.stopPropagation(); }); }"
    '">'
)


def type_into(box: str, value: str) -> str:
    """JavaScript that types ``value`` (an expression) into the text box ``box`` (its
    uuid: its label's ``for``), as a user would: React's value setter, then an input
    event. A page snippet's way to send the server something viser's HTML cannot
    (a click on the map, the page's URL). It needs the box on the page (visible to
    the guard; page CSS may hide it)."""
    return (
        f"const label = document.querySelector('label[for=\"{box}\"]'); "
        "const input = label.closest('div:has(input)').querySelector('input'); "
        "const set = Object.getOwnPropertyDescriptor(HTMLInputElement.prototype, 'value').set; "
        "set.call(input, ''); input.dispatchEvent(new Event('input', { bubbles: true })); "
        f"set.call(input, {value}); input.dispatchEvent(new Event('input', {{ bubbles: true }})); "
    )


def hide_box(box: str) -> str:
    """Page CSS that hides the text box ``box`` (a snippet's, ``type_into``): viser 1.1
    wraps a labelled input as div > div.mantine-Flex-root > div > p > label, then the input."""
    return f'div:has(> div > div > p > label[for="{box}"]) {{ display: none; }} '


def uuid_of(handle) -> str:
    """The id of a GUI handle: the ``id`` of its element in the page's DOM and the key
    of its messages on the wire. viser 1.1: ``handle._impl.uuid`` (no public
    accessor). Needed for page CSS aimed at one control (``Dashboard._style``) and by
    tests that find a control's element or send it messages."""
    return handle._impl.uuid


def on_upload_start(server: viser.ViserServer, callback: Callable[[Any, str, int], bool]) -> bool:
    """Call ``callback(client, filename, size_bytes)`` as soon as a browser announces
    an upload (before any of its parts); when it returns False, viser forgets the
    transfer and drops every part that follows, unbuffered. ``client`` is the
    sender's ``ClientHandle`` (None once it has left). False if this viser lacks what
    it relies on (then uploads are only cut by ``Guard.upload_part``).

    viser 1.1 has no upload limit and no such hook. This relies on: the server's
    message dispatch (``server.gui._websock_interface.register_handler``), the
    announcement message (``viser._messages.FileTransferStartUpload``), and viser's
    per-transfer state (``server.gui._current_file_upload_states``), which viser's
    own handler creates first (it registers in ``GuiApi.__init__``, so it runs before
    this one)."""
    try:
        states = _upload_states(server)
        iface = server.gui._websock_interface
    except AttributeError:
        return False

    def start(client_id, message: _messages.FileTransferStartUpload) -> None:
        client = server.get_clients().get(client_id)
        if not callback(client, message.filename, message.size_bytes):
            states.pop(message.transfer_uuid, None)

    iface.register_handler(_messages.FileTransferStartUpload, start)
    return True


def acks_to_uploader(server: viser.ViserServer) -> int:
    """Make viser's upload handlers send their progress messages to the uploading page
    only; the number of handlers so routed (2, or 0 where this viser lacks them).

    viser 1.1's ``GuiApi._handle_file_transfer_start`` and ``_handle_file_transfer_part``
    queue each ``FileTransferPartAck`` on ``self._websock_interface``, the server's
    broadcast. Every other page with an upload button on screen then showed "Uploading
    undefined (1.9M)", a transfer it never started, next to its own downloads. Here each
    of the two handlers, as registered in ``server.gui._websock_interface``'s list, is
    replaced by a call of the same function on a view of the ``GuiApi`` whose
    ``_websock_interface`` is the uploading client's own connection
    (``ClientHandle._websock_connection``, as ``send_file_download`` uses). A sender that
    has left gets viser's handler unchanged (its acks reach no one)."""
    gui = server.gui
    try:
        handlers = _incoming_handlers(server)
    except AttributeError:
        return 0
    routed = 0
    for cls, name in (
        (_messages.FileTransferStartUpload, "_handle_file_transfer_start"),
        (_messages.FileTransferPart, "_handle_file_transfer_part"),
    ):
        method = getattr(gui, name, None)
        listed = handlers.get(cls, [])
        if method is None or method not in listed:
            continue

        def to_sender(client_id, message, function=method.__func__, method=method):
            client = server.get_clients().get(client_id)
            if client is None:
                return method(client_id, message)
            return function(_SendsTo(gui, client._websock_connection), client_id, message)

        listed[listed.index(method)] = to_sender
        routed += 1
    return routed


class _SendsTo:
    """``gui`` as its own methods see it, but sending on ``connection``."""

    def __init__(self, gui, connection) -> None:
        self._gui = gui
        self._websock_interface = connection

    def __getattr__(self, name: str):
        return getattr(self._gui, name)


def _input_handles(gui) -> dict[str, Any]:
    """uuid → input handle of a GUI (the server's, or a browser's own): viser 1.1's
    ``GuiApi._gui_input_handle_from_uuid``, where its own ``GuiUpdateMessage`` handler
    finds the control a browser update names (the guard looks the control up the same
    way, to check the value against it)."""
    return gui._gui_input_handle_from_uuid


def _upload_states(server: viser.ViserServer) -> dict[str, dict]:
    """transfer uuid → viser 1.1's buffer of an upload in progress
    (``GuiApi._current_file_upload_states``): its announced size, the bytes so far.
    Removing an entry makes viser drop the transfer's later parts."""
    return server.gui._current_file_upload_states


def _incoming_handlers(server: viser.ViserServer) -> dict[type, list]:
    """message class → handlers, run in list order: viser 1.1's
    ``WebsockServer._incoming_handlers``. ``register_handler`` can only append; the
    guard must run *before* viser's own handlers, so it inserts at the front."""
    return server.gui._websock_interface._incoming_handlers


def _update_callbacks(handle) -> list:
    """The list of a handle's ``on_update`` callbacks (viser 1.1: ``handle._impl.update_cb``),
    edited in place to wrap each in its lock (viser can add callbacks, not replace them)."""
    return handle._impl.update_cb


def cast_props_by_kind() -> bool:
    """Make viser's cast of an assigned property decide once per type hint what it does;
    False where this viser lacks the method (its own cast then applies).

    viser 1.1's ``AssignablePropsBase._cast_value_recursive`` compares the hint with four
    ``npt.NDArray[...]`` aliases that it builds anew on each call, and calls itself for
    each element of a tuple: a chart's data, a tuple of arrays, costs that per column on
    every push, about 40 % of a page's push here. The same casts (an array hint:
    that dtype; a uint8 array named "...color...": ``colors_to_uint8``; another array: as
    it is; ``tuple[T, ...]``: each element as T; else as it is), with each hint's kind
    kept in a cache: a push of the paper run's page took 1.36 ms against 2.27 ms (medians,
    side by side). Process-wide (a class attribute), idempotent;
    ``tests/test_viser_casts.py`` holds it to viser's own on every hint of viser's props."""
    try:
        from viser import _assignable_props_api as api

        base, colors_to_uint8 = api.AssignablePropsBase, api.colors_to_uint8
        original = base._cast_value_recursive
    except (ImportError, AttributeError):
        return False
    if getattr(original, "by_kind", False):
        return True

    @functools.cache
    def kind(hint) -> tuple[str, Any]:
        for dtype in (np.float16, np.float32, np.float64):
            if hint == npt.NDArray[dtype]:
                return "array", dtype
        if hint == npt.NDArray[np.uint8]:
            return "uint8", None
        args = getattr(hint, "__args__", None)
        if getattr(hint, "__origin__", None) is tuple and args is not None and len(args) == 2 and args[1] is ...:
            return "tuple", args[0]
        return "other", None

    def cast(self, hint, value, prop_name: str):
        try:
            what, arg = kind(hint)
        except TypeError:  # an unhashable hint: viser's own way
            return original(self, hint, value, prop_name)
        if what == "array":
            return np.asarray(value).astype(arg)
        if what == "uint8" and "color" in prop_name:
            return colors_to_uint8(value)
        if isinstance(value, np.ndarray):
            return value
        if what == "tuple" and isinstance(value, tuple):
            return tuple(cast(self, arg, item, prop_name) for item in value)
        return value

    cast.by_kind = True
    cast.original = original
    base._cast_value_recursive = cast
    return True
