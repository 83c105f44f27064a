"""Open a page in Debian's headless Chromium (driven by Playwright) and record what a user's
browser would show: console messages, page errors, every request, the drawn plots and the
video element. Importable from every test directory (``tests/`` is on the path through its
conftest)."""

from __future__ import annotations

import dataclasses
import pathlib
import shutil

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
# As a server runs it: no sandbox for root, no GPU, none of Chromium's own background traffic
# (that would be requests the page did not make).
ARGS = (
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
)


@dataclasses.dataclass
class Visit:
    console: list  # (type, text) of every console message
    errors: list  # uncaught exceptions of the page
    requests: list  # URLs the page asked for, in order
    plots: int  # plotly graph divs
    drawn: list  # per graph div: the number of drawn traces (g.trace elements)
    video: dict | None  # the <video> element's readyState, duration, videoWidth; None if absent
    screenshot: pathlib.Path | None


def visit(page: pathlib.Path, screenshot: pathlib.Path | None = None) -> Visit:
    """Load ``page`` (a file) in headless Chromium and wait until its plots are drawn."""
    from playwright.sync_api import sync_playwright

    if not pathlib.Path(CHROMIUM).exists():
        raise RuntimeError(
            "Chromium is missing; run `bash scripts/install-system-deps.sh` (Debian's chromium)"
        )
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=list(ARGS))
        try:
            tab = browser.new_page(viewport={"width": 1280, "height": 900})
            console, errors, requests = [], [], []
            tab.on("console", lambda m: console.append((m.type, m.text)))
            tab.on("pageerror", lambda e: errors.append(str(e)))
            tab.on("request", lambda r: requests.append(r.url))
            tab.goto(page.resolve().as_uri(), wait_until="load")
            n = tab.locator(".js-plotly-plot").count()
            if n:  # plotly marks each finished graph with its traces
                tab.wait_for_function(
                    "n => document.querySelectorAll('.js-plotly-plot g.trace').length > 0 && "
                    "document.querySelectorAll('.js-plotly-plot').length == n",
                    arg=n,
                    timeout=30_000,
                )
            drawn = tab.evaluate(
                "() => Array.from(document.querySelectorAll('.js-plotly-plot'), "
                "d => d.querySelectorAll('g.trace').length)"
            )
            video = None
            if tab.locator("video").count():
                tab.wait_for_function(
                    "() => document.querySelector('video').readyState >= 1 || "
                    "document.querySelector('video').error",
                    timeout=30_000,
                )
                video = tab.evaluate(
                    "() => { const v = document.querySelector('video'); return {readyState: "
                    "v.readyState, duration: v.duration, videoWidth: v.videoWidth, error: "
                    "v.error ? v.error.code : null}; }"
                )
            if screenshot is not None:
                tab.screenshot(path=str(screenshot), full_page=False)
        finally:
            browser.close()
    return Visit(console, errors, requests, n, drawn, video, screenshot)
