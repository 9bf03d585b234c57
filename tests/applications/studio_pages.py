"""What the studio's browser tests share: the system's Chromium driven by Playwright, a studio
server on a free loopback port, a page on it, and the page's coordinates of a drawing's points.

Playwright drives the system's Chromium (Debian's ``chromium``; ``AMORSYN_CHROMIUM`` names
another) with the flags this machine needs. Without a browser (or without axe-core for the
accessibility test) the tests are skipped with the reason, unless ``AMORSYN_REQUIRE_BROWSER=1``
(set by ``.ci/run``, which installs both): then they fail, so that CI never skips them.
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import threading
import time
import urllib.request
from pathlib import Path

import pytest

AXE = Path(__file__).parent / "axe" / "node_modules" / "axe-core" / "axe.min.js"
REQUIRED = os.environ.get("AMORSYN_REQUIRE_BROWSER") == "1"
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking"]


def chromium_path() -> str | None:
    if os.environ.get("AMORSYN_CHROMIUM"):
        return os.environ["AMORSYN_CHROMIUM"]
    for name in ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable"):
        if shutil.which(name):
            return shutil.which(name)
    return None


CHROMIUM = chromium_path()


def need(ok: bool, reason: str) -> None:
    """Skip with ``reason`` when ``ok`` is false, or fail where the browser tests are required."""
    if not ok:
        (pytest.fail if REQUIRED else pytest.skip)(reason)


def start_studio(**options):
    """A studio server on a free loopback port in a thread: (url, uvicorn server, thread)."""
    import uvicorn

    from amorsyn.applications.studio.app import create_app

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    config = uvicorn.Config(create_app(**options), host="127.0.0.1", port=port, log_level="warning", lifespan="on")
    instance = uvicorn.Server(config)
    thread = threading.Thread(target=instance.run, daemon=True)
    thread.start()
    url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 120
    while True:  # the page answers at once; the models load in the background
        try:
            if json.load(urllib.request.urlopen(f"{url}/api/status", timeout=2))["ready"]:
                return url, instance, thread
        except OSError:
            pass
        assert time.monotonic() < deadline, "the studio's models did not load"
        time.sleep(0.2)


def stop_studio(instance, thread) -> None:
    instance.should_exit = True
    thread.join(timeout=10)


def launch(playwright):
    need(CHROMIUM is not None, "no Chromium on this machine (apt-get install chromium, or set AMORSYN_CHROMIUM)")
    return playwright.chromium.launch(executable_path=CHROMIUM, headless=True, args=FLAGS)


def open_page(browser, url: str, viewport=(1200, 760)):
    """A new page on ``url`` once its first answers are in: (page, context, JavaScript errors, failed requests)."""
    context = browser.new_context(viewport={"width": viewport[0], "height": viewport[1]}, accept_downloads=True)
    page = context.new_page()
    errors: list[str] = []
    failed: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.on("response", lambda r: failed.append(f"{r.status} {r.url}") if r.status >= 400 else None)
    page.goto(url)
    wait_ready(page)
    return page, context, errors, failed


def wait_ready(page) -> None:
    page.wait_for_function(
        "window.studio && studio.soft.answers >= 1 && !studio.soft.inFlight && studio.ballistic.last"
    )


def client_point(page, canvas: str, x: float, y: float) -> tuple[float, float]:
    """The page coordinates of world point (x, y) of the drawing on ``canvas``."""
    return page.evaluate(
        """([canvas, x, y]) => {
            const c = document.getElementById(canvas), r = c.getBoundingClientRect();
            const tabs = {"sr-canvas": studio.soft, "fiber-canvas": studio.fiber, "bal-canvas": studio.ballistic};
            const v = tabs[canvas].view;
            return [r.left + v.px(x) * r.width / c.width, r.top + v.py(y) * r.height / c.height];
        }""",
        [canvas, x, y],
    )


def drag(page, canvas: str, points) -> None:
    """Press at the first world point, move through the others (page coordinates may leave the canvas), release."""
    page.mouse.move(*client_point(page, canvas, *points[0]))
    page.mouse.down()
    for p in points[1:]:
        page.mouse.move(*(client_point(page, canvas, *p) if len(p) == 2 else p[1:]))
    page.mouse.up()


def wait_soft_current(page) -> None:
    page.wait_for_function("!studio.soft.inFlight && !studio.soft.pending && studio.soft.isCurrent()")


def wait_fiber_current(page) -> None:
    page.wait_for_function("!studio.fiber.inFlight && !studio.fiber.pending && studio.fiber.isCurrent()")


def set_field(page, selector: str, value) -> None:
    """Type ``value`` into a field and leave it, as a person does (a change event)."""
    page.fill(selector, str(value))
    page.eval_on_selector(selector, "el => el.blur()")
