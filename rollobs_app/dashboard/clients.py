"""Small things the server does for the browsers: a notification on one page, and the
notices a run has queued for them."""

from __future__ import annotations

import queue


def notify(client, title: str, body: str, color: str = "blue") -> None:
    """A notification on one browser's page (none if it has gone)."""
    try:
        client.add_notification(title, body, color=color, auto_close_seconds=8.0)
    except Exception:
        pass


def drain(q: queue.Queue) -> list:
    """What ``q`` holds now, taken out."""
    out = []
    while True:
        try:
            out.append(q.get_nowait())
        except queue.Empty:
            return out
