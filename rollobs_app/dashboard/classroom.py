"""A classroom (docs/classroom.md): one presenter, many viewers, and a private run for
each viewer who asks for one.

Every browser has a page of its own, on viser's per-client GUI and scene (``app.Page``):

* a *viewer*'s by default: the lecture's run seen live, and no control that changes it;
* the *presenter*'s once its page has shown the token printed at start: its URL
  carries ``?token=…``, which a page snippet types into a hidden box of the page
  (viser's HTML cannot send, and its websocket URL drops the query), compared in
  constant time (``secrets.compare_digest``);
* a *private* run's: *Try it yourself* forks the lecture's run as it is at that moment
  (``LiveRun.fork``), with its own controls; *Back to the lecture*, or the page
  closing, ends it. At most ``max_private`` at once; the one refused is told so.

The server enforces the roles, not the page: viser hands a browser's updates to the
shared GUI and to that browser's own page only, so a viewer's page has no control to
name, and the guard (``guard.Guard``) refuses and logs, once per browser, an update of
a control that is not on the sender's page. Pages are built, swapped and framed on the
UI thread; viser's connect callbacks and the buttons only enqueue."""

from __future__ import annotations

import html
import queue
import secrets
import sys
import time
from collections.abc import Callable
from typing import TYPE_CHECKING

from .clients import drain, notify
from .guard import hide_box, type_into, uuid_of

if TYPE_CHECKING:
    from .live import LiveRun

PRESENTER, VIEWER, PRIVATE = "presenter", "viewer", "private"
VIEWER_BUDGET = 0.1  # [s] of a UI frame for viewers' pages, at most (classroom.frame)
VIEWER_HZ = 10.0  # snapshots per second of a viewer's page and of a private run (the lecture's: 25)
MAX_PRIVATE = 8  # private runs at once, by default (2 cores: docs/classroom.md)


class Classroom:
    """The pages of a classroom's browsers, by client id, and the private runs."""

    def __init__(self, dash, page: Callable, max_private: int = MAX_PRIVATE) -> None:
        # (``dash``, an ``app.Dashboard``, and ``page``, ``app.Page``, are handed down:
        # that module builds on this one, which does not import it)
        self.dash, self.max_private = dash, max_private
        self._new_page = page
        self.token = secrets.token_urlsafe(16)
        self.pages: dict = {}  # client id → its page
        self.private: dict[int, LiveRun] = {}
        self._todo: queue.Queue = queue.Queue()  # (what, client) for the UI thread
        self._clients: dict[int, object] = {}
        self._turn = 0  # the viewer's page the UI thread pushed last (in turn, when it is behind)
        dash.server.on_client_connect(lambda client: self._todo.put(("join", client)))
        dash.server.on_client_disconnect(lambda client: self._todo.put(("leave", client)))

    # --- what browsers ask (viser's threads: enqueue only) ----------------------------
    def claim(self, client, token: str) -> None:
        """A page showed ``token``: it becomes the presenter's if it is the token."""
        if secrets.compare_digest(str(token).encode(), self.token.encode()):
            self._todo.put(("presenter", client))
        elif token:
            print(f"rollobs classroom: browser {client.client_id} showed a wrong token", file=sys.stderr)

    def fork(self, client) -> None:
        """*Try it yourself*: a private run for ``client``, if the cap allows."""
        self._todo.put(("fork", client))

    def back(self, client) -> None:
        """*Back to the lecture*: ``client``'s private run ends; it watches again."""
        self._todo.put(("back", client))

    # --- figures ------------------------------------------------------------------------
    def counts(self) -> dict[str, int]:
        roles = [p.role for p in list(self.pages.values())]
        return {role: roles.count(role) for role in (PRESENTER, VIEWER, PRIVATE)}

    def line(self) -> str:
        """The presenter's line on the room."""
        c = self.counts()
        viewers = c[VIEWER] + c[PRIVATE]
        return (
            f"<small>Classroom: {viewers} viewer{'s' * (viewers != 1)} connected, {c[PRIVATE]} with a private run "
            f"(at most {self.max_private})</small>"
        )

    # --- the UI thread ------------------------------------------------------------------
    def frame(self) -> int:
        """Carry out what browsers asked, then push each page's newest snapshot; the
        number of pages that got one."""
        while True:
            try:
                what, client = self._todo.get_nowait()
            except queue.Empty:
                break
            getattr(self, f"_{what}")(client)
        for run in (self.dash.live, *self.private.values()):
            notices = drain(run.notices)
            if notices:
                for page in list(self.pages.values()):
                    if page.live is run and page.role != VIEWER:
                        for title, body, color in notices:
                            notify(page.client, title, body, color)
        # who comes first when the UI thread cannot serve every page at its rate: the
        # projector, again after each other page; then the private runs (a student at the
        # controls); then the viewers, in turn from where the last frame stopped, for at
        # most VIEWER_BUDGET of this frame
        pages = list(self.pages.values())
        lecture = [page for page in pages if page.role == PRESENTER]
        viewers = [page for page in pages if page.role == VIEWER]
        pushed = sum(page.frame() for page in lecture)
        for page in (page for page in pages if page.role == PRIVATE):
            pushed += page.frame() + sum(p.frame() for p in lecture)
        end = time.monotonic() + VIEWER_BUDGET
        for _ in range(len(viewers)):
            if time.monotonic() > end:
                break
            self._turn = (self._turn + 1) % len(viewers)
            pushed += viewers[self._turn].frame() + sum(p.frame() for p in lecture)
        return pushed

    def _page(self, client, role: str, live: LiveRun | None = None) -> None:
        old = self.pages.pop(client.client_id, None)
        if old is not None:
            old.close()
        page = self._new_page(self.dash, live or self.dash.live, client.gui, client.scene, client=client, role=role)
        if role == VIEWER:  # the page's URL, typed in by its snippet: the presenter's has the token
            page.token_box = box = client.gui.add_text("token", initial_value="")
            box.on_update(lambda e: self.claim(client, box.value))
            client.gui.add_html(_token_snippet(uuid_of(box)))
        self.pages[client.client_id] = page
        self._clients[client.client_id] = client

    def _join(self, client) -> None:
        self._page(client, VIEWER)

    def _presenter(self, client) -> None:
        if client.client_id in self._clients and self.pages[client.client_id].role == VIEWER:
            self._page(client, PRESENTER)

    def _fork(self, client) -> None:
        if client.client_id not in self._clients or client.client_id in self.private:
            return
        if len(self.private) >= self.max_private:
            notify(
                client,
                "No private run free",
                f"This server runs at most {self.max_private} private runs at once, and all are taken: "
                "watch the lecture, and try again when one ends.",
                "yellow",
            )
            return
        try:
            run = self.dash.live.fork(record_dir=self.dash.tmp_dir, publish_hz=VIEWER_HZ)
        except ValueError as e:  # (a lecture on a measurement log)
            notify(client, "No private run", html.escape(str(e)), "yellow")
            return
        self.private[client.client_id] = run
        self._page(client, PRIVATE, run)

    def _back(self, client) -> None:
        run = self.private.pop(client.client_id, None)
        if run is not None:
            run.stop()
            if client.client_id in self._clients:
                self._page(client, VIEWER)

    def _leave(self, client) -> None:
        run = self.private.pop(client.client_id, None)
        if run is not None:
            run.stop()
        page = self.pages.pop(client.client_id, None)
        if page is not None:
            page.close(gone=True)  # (a presenter's map stops computing)
        self._clients.pop(client.client_id, None)

    def stop(self) -> None:
        """End every private run."""
        for run in list(self.private.values()):
            run.stop()
        self.private.clear()


def _token_snippet(box: str) -> str:
    """Once per page: the URL's ``token`` typed into the box ``box`` (which it hides),
    as soon as the box is on the page."""
    js = (
        "if (!window.__rollobsToken) { window.__rollobsToken = 1; "
        "const token = new URLSearchParams(window.location.search).get('token'); "
        "const send = (k) => { "
        f"if (!document.querySelector('label[for=\"{box}\"]')) {{ if (k < 200) setTimeout(() => send(k + 1), 50); "
        f"return; }} {type_into(box, 'token')}}}; if (token) send(0); }}"
    )
    return f'<img alt="" src="data:," style="display:none" onerror="{html.escape(js)}"><style>{hide_box(box)}</style>'
