"""Screenshots of the studio's three tabs at desktop and phone size for the docs, taken in headless Chromium.

    python scripts/studio_screenshots.py [--out docs/images] [--chromium /usr/bin/chromium]

Starts the studio on a free loopback port in this process; at 1340 x 900 and at 390 x 844 (a
phone; the whole page) it drags the soft robot's target in verify mode, draws a curve on the fiber
tab for a printer profile, sets the ball's distance, and writes ``studio-soft-robot.png``,
``studio-fiber.png``, ``studio-ballistic.png`` and the same names ending ``-phone.png``. Needs the
studio extra and Playwright (the test extra) and a Chromium (Debian's ``chromium``); Playwright's
own browser download is not used.
"""

from __future__ import annotations

import argparse
import json
import shutil
import socket
import threading
import time
import urllib.request
from pathlib import Path


def start_server() -> tuple[str, object]:
    import uvicorn

    from amorsyn.applications.studio.app import create_app

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    server = uvicorn.Server(uvicorn.Config(create_app(), host="127.0.0.1", port=port, log_level="warning"))
    threading.Thread(target=server.run, daemon=True).start()
    url = f"http://127.0.0.1:{port}"
    while True:
        try:
            if json.load(urllib.request.urlopen(f"{url}/api/status", timeout=2))["ready"]:
                return url, server
        except OSError:
            pass
        time.sleep(0.2)


SIZES = {"": (1340, 900), "-phone": (390, 844)}
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking"]


def world_to_client(page, canvas: str, x: float, y: float) -> tuple[float, float]:
    return page.evaluate(
        """([canvas, x, y]) => {
            const c = document.getElementById(canvas), r = c.getBoundingClientRect();
            const v = (canvas === "sr-canvas" ? studio.soft : studio.fiber).view;
            return [r.left + v.px(x) * r.width / c.width, r.top + v.py(y) * r.height / c.height];
        }""",
        [canvas, x, y],
    )


def drag(page, canvas: str, points: list[tuple[float, float]]) -> None:
    page.locator(f"#{canvas}").scroll_into_view_if_needed()
    page.mouse.move(*world_to_client(page, canvas, *points[0]))
    page.mouse.down()
    for p in points[1:]:
        page.mouse.move(*world_to_client(page, canvas, *p))
    page.mouse.up()


def shoot(browser, url: str, out: Path, suffix: str) -> list[Path]:
    width, height = SIZES[suffix]
    phone = bool(suffix)
    page = browser.new_page(viewport={"width": width, "height": height})
    page.goto(url)
    page.wait_for_function(
        "window.studio && studio.soft.answers >= 1 && !studio.soft.inFlight && studio.ballistic.last"
    )
    page.check("input[name=sr-mode][value=verify]")
    drag(page, "sr-canvas", [(3.0, 8.0), (-1.0, 8.5), (-4.5, 7.5)])
    page.wait_for_function("!studio.soft.inFlight && !studio.soft.pending && studio.soft.isCurrent()")
    page.evaluate("window.scrollTo(0, 0)")
    written = [out / f"studio-soft-robot{suffix}.png"]
    page.screenshot(path=str(written[-1]), full_page=phone)

    page.click("button[data-tab=fiber]")
    page.wait_for_function("document.querySelectorAll('#fiber-printer option').length > 1")
    page.select_option("#fiber-printer", "cutter-mcode-axis")
    stroke = [(30 + 5 * k, 70 + 35 * ((k % 16) / 8 - 1) ** 2) for k in range(33)]
    drag(page, "fiber-canvas", stroke)
    page.wait_for_function("!studio.fiber.inFlight && !studio.fiber.pending && studio.fiber.isCurrent()")
    page.evaluate("window.scrollTo(0, 0)")
    written.append(out / f"studio-fiber{suffix}.png")
    page.screenshot(path=str(written[-1]), full_page=phone)

    page.click("button[data-tab=ballistic]")
    page.eval_on_selector("#bal-distance", "el => { el.value = '7'; el.dispatchEvent(new Event('input')); }")
    page.wait_for_function("studio.ballistic.last.distance === 7 && !studio.ballistic.inFlight")
    written.append(out / f"studio-ballistic{suffix}.png")
    page.screenshot(path=str(written[-1]), full_page=phone)
    page.close()
    return written


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", default="docs/images")
    parser.add_argument("--chromium", default=shutil.which("chromium") or shutil.which("chromium-browser"))
    args = parser.parse_args()
    if not args.chromium:
        raise SystemExit("no Chromium found: apt-get install chromium, or pass --chromium PATH")
    from playwright.sync_api import sync_playwright

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    url, server = start_server()
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=args.chromium, headless=True, args=FLAGS)
        written = [path for suffix in SIZES for path in shoot(browser, url, out, suffix)]
        browser.close()
    server.should_exit = True  # type: ignore[attr-defined]
    for path in written:
        print(path)


if __name__ == "__main__":
    main()
