"""Load on the dashboard server: a lightweight viser client and CPU/memory probes.

``WireClient`` speaks viser 1.1's websocket protocol directly, without a browser:
it connects with the ``viser-v<version>`` subprotocol, decodes the server's frames
(8-byte sizes, zstd-compressed msgpack, raw binary buffers after it) and keeps the
newest value of every GUI handle, and it sends raw client→server messages
(``GuiUpdateMessage``, file-transfer messages) exactly as the browser's worker would,
so a test can send what no widget would (out-of-range, NaN, wrong types, names of
server paths, lying upload sizes). Many of them are the "lightweight clients" of the
load tests.

``proc_cpu`` and ``proc_rss`` read ``/proc`` (no psutil): CPU seconds (user + system)
of a process and, optionally, of its descendants, and the resident set size.

Nothing here imports viser itself; it needs the packages viser brings (websockets,
msgspec, zstandard).
"""

from __future__ import annotations

import asyncio
import importlib.metadata
import os
import threading
import time
import uuid as _uuid
from collections import defaultdict
from pathlib import Path
from typing import Any

import msgspec.msgpack
import websockets.asyncio.client
import zstandard

_CLK_TCK = os.sysconf("SC_CLK_TCK")


CAMERA = {
    "type": "ViewerCameraMessage",
    "wxyz": (1.0, 0.0, 0.0, 0.0),
    "position": (0.0, 0.0, 5.0),
    "fov": 1.0,
    "near": 0.01,
    "far": 1000.0,
    "image_height": 600,
    "image_width": 800,
    "look_at": (0.0, 0.0, 0.0),
    "up_direction": (0.0, 0.0, 1.0),
}


def viser_protocol() -> str:
    return "viser-v" + importlib.metadata.version("viser")


def decode_frame(raw: bytes) -> list[dict]:
    """The messages of one server→client websocket frame (binary buffers left as
    placeholders)."""
    n_inner = int.from_bytes(raw[0:8], "little")
    n_comp = int.from_bytes(raw[8:16], "little")
    inner = zstandard.ZstdDecompressor().decompress(raw[16 : 16 + n_comp], max_output_size=n_inner)
    return list(msgspec.msgpack.decode(inner)["messages"])


class WireClient:
    """One websocket connection to a viser server, run on its own thread.

    ``decode=False`` only counts frames and bytes (the cheapest client, for load).
    """

    def __init__(self, url: str, *, decode: bool = True) -> None:
        self.url = url.replace("http://", "ws://").replace("https://", "wss://")
        self.decode = decode
        self.frames = 0
        self.bytes = 0
        self.values: dict[str, Any] = {}  # uuid → newest value (inputs)
        self.props: dict[str, dict[str, Any]] = defaultdict(dict)  # uuid → newest props
        self.labels: dict[str, str] = {}  # label → uuid (the first control so labelled)
        self.container: dict[str, str] = {}  # uuid → uuid of the folder/tab it sits in
        self.notifications: list[tuple[str, str]] = []  # (title, body)
        self.closed: str | None = None  # why the connection ended
        self._lock = threading.Lock()
        self._loop = asyncio.new_event_loop()
        self._ws = None
        self._ready = threading.Event()
        self._thread = threading.Thread(target=self._run, name="wire-client", daemon=True)

    # --- lifecycle --------------------------------------------------------------------
    def start(self, timeout: float = 10.0) -> WireClient:
        self._thread.start()
        if not self._ready.wait(timeout):
            raise TimeoutError(f"{self.url}: no websocket connection within {timeout:g} s")
        if self._ws is None:
            raise ConnectionError(f"{self.url}: {self.closed}")
        return self

    def close(self) -> None:
        """Close the socket; the thread ends with its receive loop."""
        if self._ws is not None and self._thread.is_alive():
            try:
                self._loop.call_soon_threadsafe(lambda: asyncio.ensure_future(self._ws.close()))
            except RuntimeError:  # the loop ended meanwhile (the server closed first)
                pass
        self._thread.join(10.0)

    def __enter__(self) -> WireClient:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    def _run(self) -> None:
        asyncio.set_event_loop(self._loop)
        try:
            self._loop.run_until_complete(self._main())
            # a close() still finishing its handshake when the receive loop ended
            pending = asyncio.all_tasks(self._loop)
            if pending:
                self._loop.run_until_complete(asyncio.wait(pending, timeout=5.0))
        finally:
            self._loop.close()

    async def _main(self) -> None:
        try:
            ws = await websockets.asyncio.client.connect(
                self.url, subprotocols=[viser_protocol()], max_size=None, compression=None
            )
        except Exception as e:
            self.closed = f"{type(e).__name__}: {e}"
            self._ready.set()
            return
        self._ws = ws
        try:
            # viser counts a client as connected (and runs GUI callbacks for it) only
            # after its first camera message, as the browser sends on load
            await ws.send(msgspec.msgpack.encode(CAMERA))
        finally:
            self._ready.set()
        try:
            async for raw in ws:
                self.frames += 1
                self.bytes += len(raw)
                if self.decode:
                    self._absorb(decode_frame(raw))
        except websockets.exceptions.ConnectionClosed as e:
            self.closed = f"closed: {e}"
        else:
            self.closed = "closed"

    def _absorb(self, messages: list[dict]) -> None:
        with self._lock:
            for m in messages:
                kind = m.get("type", "")
                if kind == "GuiUpdateMessage":
                    for k, v in m["updates"].items():
                        if k == "value":
                            self.values[m["uuid"]] = v
                        else:
                            self.props[m["uuid"]][k] = v
                elif kind == "GuiRemoveMessage":
                    self._forget(m["uuid"])
                elif kind in ("NotificationShowMessage", "NotificationUpdateMessage"):
                    self.notifications.append((m["props"]["title"], m["props"]["body"]))
                elif "uuid" in m and isinstance(m.get("props"), dict):
                    u = m["uuid"]
                    self.props[u].update(m["props"])
                    if isinstance(m.get("container_uuid"), str):
                        self.container[u] = m["container_uuid"]
                    if "value" in m:
                        self.values[u] = m["value"]
                    label = m["props"].get("label")
                    if isinstance(label, str):
                        self.labels.setdefault(label, u)

    def _forget(self, uuid: str) -> None:
        """A removed element and what sits in it, as the page drops them (caller holds the lock)."""
        gone = {uuid}
        while True:
            inner = {u for u, c in self.container.items() if c in gone} - gone
            if not inner:
                break
            gone |= inner
        for u in gone:
            self.props.pop(u, None)
            self.values.pop(u, None)
            self.container.pop(u, None)
        for label in [k for k, u in self.labels.items() if u in gone]:
            del self.labels[label]

    # --- reads ---------------------------------------------------------------------------
    def value(self, uuid: str) -> Any:
        with self._lock:
            return self.values.get(uuid)

    def content(self, uuid: str) -> Any:
        """A markdown handle's newest text (viser 1.1 sends it as the ``_markdown`` prop)."""
        with self._lock:
            p = self.props.get(uuid, {})
            return p.get("_markdown", p.get("content"))

    def uuid_of(self, label_prefix: str) -> str:
        with self._lock:
            for label, u in self.labels.items():
                if label.startswith(label_prefix):
                    return u
        raise KeyError(label_prefix)

    def wait(self, pred, timeout: float = 10.0, step: float = 0.02) -> bool:
        return wait_until(pred, timeout, step)

    # --- sends ------------------------------------------------------------------------
    def send(self, message: dict[str, Any]) -> None:
        """One raw client→server message (a dict with ``type``), msgpack-encoded as
        the browser sends it."""
        self.send_raw(msgspec.msgpack.encode(message))

    def send_raw(self, data: bytes) -> None:
        if self._ws is None:
            raise ConnectionError(f"{self.url}: not connected")
        asyncio.run_coroutine_threadsafe(self._ws.send(data), self._loop).result(10.0)

    def update(self, uuid: str, **updates: Any) -> None:
        """A ``GuiUpdateMessage``: what a widget sends when the user changes it."""
        self.send({"type": "GuiUpdateMessage", "uuid": uuid, "updates": updates})

    def click(self, uuid: str, value: Any = True) -> None:
        self.update(uuid, value=value)

    def upload(
        self, uuid: str, name: str, content: bytes, *, declared_size: int | None = None, part_size: int = 512 * 1024
    ) -> str:
        """An upload as the browser sends it (start, then parts); ``declared_size``
        may lie. The transfer's uuid."""
        tid = str(_uuid.uuid4())
        parts = [content[i : i + part_size] for i in range(0, len(content), part_size)]
        self.send(
            {
                "type": "FileTransferStartUpload",
                "source_component_uuid": uuid,
                "transfer_uuid": tid,
                "filename": name,
                "mime_type": "application/octet-stream",
                "part_count": len(parts),
                "size_bytes": len(content) if declared_size is None else declared_size,
            }
        )
        for i, p in enumerate(parts):
            self.send(
                {
                    "type": "FileTransferPart",
                    "source_component_uuid": uuid,
                    "transfer_uuid": tid,
                    "part_index": i,
                    "content": p,
                }
            )
        return tid


def wait_until(pred, timeout: float = 10.0, step: float = 0.02) -> bool:
    """Poll ``pred`` until it holds or ``timeout`` seconds pass; its last value."""
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < timeout:
        if pred():
            return True
        time.sleep(step)
    return bool(pred())


# --- /proc probes ------------------------------------------------------------------------------
def _stat_fields(pid: int) -> list[str]:
    text = Path(f"/proc/{pid}/stat").read_text()
    return text[text.rindex(")") + 2 :].split()  # fields from 3 (state) on


def proc_cpu(pid: int, children: bool = False) -> float:
    """CPU seconds (user + system) of ``pid``; with ``children``, plus every live
    descendant's (threads are counted in their process)."""
    try:
        f = _stat_fields(pid)
    except (FileNotFoundError, ProcessLookupError):
        return 0.0
    total = (int(f[11]) + int(f[12])) / _CLK_TCK  # utime, stime
    if children:
        total += (int(f[13]) + int(f[14])) / _CLK_TCK  # cutime, cstime: children already reaped
        for child in descendants(pid):
            try:
                g = _stat_fields(child)
            except (FileNotFoundError, ProcessLookupError):
                continue
            total += (int(g[11]) + int(g[12])) / _CLK_TCK
    return total


def descendants(pid: int) -> list[int]:
    """Live descendants of ``pid`` (from /proc/*/stat parent ids)."""
    parent: dict[int, list[int]] = defaultdict(list)
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            ppid = int(_stat_fields(int(d.name))[1])
        except (FileNotFoundError, ProcessLookupError, ValueError, IndexError):
            continue
        parent[ppid].append(int(d.name))
    out, todo = [], [pid]
    while todo:
        for c in parent.get(todo.pop(), []):
            out.append(c)
            todo.append(c)
    return out


def proc_rss(pid: int) -> int:
    """Resident set size of ``pid`` in bytes (VmRSS)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) * 1024
    return 0


def proc_threads(pid: int) -> int:
    return len(list(Path(f"/proc/{pid}/task").iterdir()))
