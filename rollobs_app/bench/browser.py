"""The dashboard in headless Chromium (playwright), as on this kind of machine
(docs/architecture.md, "Testing the dashboard"): software WebGL, a fresh context per
page. Test and bench tooling, not the product: used by the browser tests, the
dashboard rows of ``rollobs bench`` and

    python -m rollobs_app.bench.browser docs/dashboard.png

which takes the docs' screenshot of the real page. The browser is the Chromium at
``$ROLLOBS_CHROMIUM``, by default Debian's ``/usr/bin/chromium``. playwright comes
with the ``bench`` extra (``pip install 'rollobs[bench]'``, which ``test`` includes);
nothing here imports it before it is needed.
"""

from __future__ import annotations

import os
import socket
import sys
import time
from pathlib import Path
from typing import Any

DEFAULT_CHROMIUM = "/usr/bin/chromium"  # Debian's; ROLLOBS_CHROMIUM names another
ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
VIEWPORT = (1500, 950)


def executable() -> str:
    """The Chromium to launch: ``$ROLLOBS_CHROMIUM``, else Debian's path."""
    return os.environ.get("ROLLOBS_CHROMIUM") or DEFAULT_CHROMIUM


def unavailable() -> str | None:
    """Why the browser cannot run here (one line), or None."""
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        return "needs playwright (pip install 'rollobs[bench]')"
    if not Path(executable()).exists():
        return f"needs Chromium at {executable()} (set ROLLOBS_CHROMIUM to its path)"
    return None


def launch(p) -> Any:
    """A headless Chromium from a started ``sync_playwright()``."""
    return p.chromium.launch(executable_path=executable(), headless=True, args=ARGS)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def port_is_free(port: int, host: str = "127.0.0.1") -> bool:
    """A new server can listen on it (as servers do, with SO_REUSEADDR)."""
    with socket.socket() as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, port))
        except OSError:
            return False
    return True


def open_page(browser, dash, viewport: tuple[int, int] = VIEWPORT, timeout: float = 60.0):
    """(context, page) on the dashboard, once its controls show and the server counts
    the client."""
    ctx = browser.new_context(viewport={"width": viewport[0], "height": viewport[1]}, accept_downloads=True)
    page = ctx.new_page()
    page.goto(dash.url)
    page.get_by_role("tab", name="Run").first.wait_for(timeout=timeout * 1000)
    t0 = time.perf_counter()
    while not dash.server.get_clients() and time.perf_counter() - t0 < timeout:
        page.wait_for_timeout(50)
    if not dash.server.get_clients():
        ctx.close()
        raise RuntimeError("the browser did not connect to the dashboard")
    return ctx, page


def dismiss_notifications(page) -> None:
    """Close the notifications on screen (headless Chromium warns about software WebGL)."""
    for button in page.locator(".mantine-Notification-root .mantine-CloseButton-root").all():
        try:
            button.click(timeout=2000)
        except Exception:  # it closed by itself meanwhile
            pass


VIEWS = ("run", "map", "lecture", "log", "variants", "innovation")
# --view variants: the paper's gains as a variant beside a main observer with Γ ×10
VARIANT = {"name": "paper gains", "Gamma": [5000.0, 5000.0]}
SAMPLE_LOG = Path(__file__).resolve().parents[2] / "tests" / "data" / "synthetic_log.csv"  # --view log


def screenshot(
    path: str | Path,
    *,
    scenario: str = "paper_mu_split",
    seconds: float = 9.0,
    viewport: tuple[int, int] = (1600, 1000),
    view: str = "run",
) -> Path:
    """A PNG of the live page, paused once the run has reached ``seconds`` of simulated
    time (the paper's friction jump is at 5 s, so θ̂ shows the re-convergence).
    ``view``: the Run tab; the Map tab with its default map computed; or lecture mode
    after its first step; or the run on the synthetic sample log (to its end); or with
    an observer variant beside the main one; or (``innovation``) the sample log pinned at
    its end, then run again with Γ ×10 from its start, at its innovation chart."""
    from playwright.sync_api import sync_playwright

    from ..dashboard.app import Dashboard
    from ..dashboard.guard import uuid_of
    from ..dashboard.lecture import STEPS

    path = Path(path)
    dash = Dashboard(
        scenario,
        port=free_port(),
        speed=2.0,
        lecture=view == "lecture",
        log=SAMPLE_LOG if view in ("log", "innovation") else None,
    ).start()
    try:
        with sync_playwright() as p:
            browser = launch(p)
            try:
                ctx, page = open_page(browser, dash, viewport)
                page.wait_for_timeout(1500)
                dismiss_notifications(page)
                if view == "lecture":
                    page.get_by_role("button", name=STEPS[0].title).click()
                if view == "variants":
                    dash.live.edit("observer.variant", [VARIANT])
                    dash.live.edit("observer.Gamma", [5e4, 5e4], follow=True)
                    while not dash.live.latest.variants:  # applied: the run restarts from t = 0
                        page.wait_for_timeout(100)
                deadline = time.perf_counter() + 120.0
                while (
                    dash.live.latest.t < seconds
                    and dash.live.latest.status != "finished"
                    and time.perf_counter() < deadline
                ):
                    page.wait_for_timeout(200)
                dash.live.pause()  # a still frame: plots, text and scene from one snapshot
                if view == "innovation":
                    page.wait_for_timeout(800)
                    dash.pin_now()
                    gamma = dash.live.latest.scenario.observer.Gamma
                    dash.live.set_from_start(True)
                    dash.live.edit("observer.Gamma", [10 * g for g in gamma])
                    while dash.live.latest.scenario.observer.Gamma == gamma or dash.live.latest.status != "finished":
                        page.wait_for_timeout(200)
                    page.wait_for_timeout(1500)
                    dismiss_notifications(page)
                    page.evaluate(
                        "(id) => window.__viserTestpoints.uplots[id].chart.root.scrollIntoView({block: 'center'})",
                        uuid_of(dash.p_y),
                    )
                if view == "map":
                    page.get_by_role("tab", name="Map").click()
                    page.get_by_role("button", name="Compute map").click()
                    page.get_by_text(" runs in ").first.wait_for(timeout=300_000)
                    page.locator('svg[aria-label="tuning map"]').scroll_into_view_if_needed()
                page.wait_for_timeout(1500)
                dismiss_notifications(page)
                path.parent.mkdir(parents=True, exist_ok=True)
                page.screenshot(path=str(path))
                ctx.close()
            finally:
                browser.close()
    finally:
        dash.stop()
    return path


def rerun_screenshot(
    rrd: str | Path, path: str | Path, *, seconds: float = 60.0, viewport: tuple[int, int] = (1600, 1000)
) -> Path:
    """A PNG of Rerun's web viewer on the recording ``rrd`` with its stored layout
    (``rerun --serve-web``; software rendering needs about ``seconds`` to draw it)."""
    import os
    import signal
    import subprocess

    from playwright.sync_api import sync_playwright

    path, web, grpc = Path(path), free_port(), free_port()
    rerun = Path(sys.executable).with_name("rerun")
    # its own process group: `rerun` is a launcher that starts the viewer's server as a child
    server = subprocess.Popen(
        [
            str(rerun),
            "--serve-web",
            "--web-viewer-port",
            str(web),
            "--port",
            str(grpc),
            "--bind",
            "127.0.0.1",
            str(rrd),
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    try:
        with sync_playwright() as p:
            browser = launch(p)
            try:
                page = browser.new_page(viewport={"width": viewport[0], "height": viewport[1]})
                time.sleep(3.0)  # the viewer's server starts
                page.goto(f"http://127.0.0.1:{web}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{grpc}%2Fproxy")
                page.wait_for_timeout(seconds * 1000)
                path.parent.mkdir(parents=True, exist_ok=True)
                page.screenshot(path=str(path))
            finally:
                browser.close()
    finally:
        os.killpg(server.pid, signal.SIGKILL)  # the launcher and the server it started
        server.wait()
    return path


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    view, rrd = "run", None
    if len(argv) == 3 and argv[1] == "--view" and argv[2] in VIEWS:
        view, argv = argv[2], argv[:1]
    elif len(argv) == 3 and argv[1] == "--rerun":
        rrd, argv = argv[2], argv[:1]
    if len(argv) != 1:
        print(
            f"usage: python -m rollobs_app.bench.browser OUT.png [--view {'|'.join(VIEWS)} | --rerun FILE.rrd]",
            file=sys.stderr,
        )
        return 2
    reason = unavailable()
    if reason:
        print(f"rollobs: error: the screenshot {reason}", file=sys.stderr)
        return 2
    print(screenshot(argv[0], view=view) if rrd is None else rerun_screenshot(rrd, argv[0]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
