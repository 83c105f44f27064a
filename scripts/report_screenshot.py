"""The README's picture of a report: ``python scripts/report_screenshot.py runs/stepover
docs/images/report.png`` opens DIR/report.html in headless Chromium (Debian's ``chromium``,
driven by Playwright from the test extras) and saves the top of the page with the first
panels of the figure (the video as a still frame, without its controls)."""

import argparse
import pathlib

from playwright.sync_api import sync_playwright

ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--no-first-run"]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("directory", type=pathlib.Path)
    p.add_argument("png", type=pathlib.Path)
    p.add_argument("--height", type=int, default=1300, help="pixels of the page to keep")
    p.add_argument("--video-time", type=float, default=3.0, help="the video's frame, s")
    a = p.parse_args()
    page = (a.directory / "report.html").resolve()
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path="/usr/bin/chromium", args=ARGS)
        tab = browser.new_page(viewport={"width": 1200, "height": a.height})
        tab.goto(page.as_uri())
        tab.wait_for_selector(".js-plotly-plot g.trace")
        # a frame from the middle of the video rather than its first
        tab.evaluate(
            "() => new Promise(r => { const v = document.querySelector('video'); if (!v) r(); "
            "v.addEventListener('seeked', r, {once: true}); v.currentTime = a_time; })".replace(
                "a_time", str(a.video_time)
            )
        )
        # the media controls' loading spinner would stand over the still frame
        tab.evaluate(
            "() => { const v = document.querySelector('video'); if (v) v.controls = false; }"
        )
        tab.wait_for_timeout(500)
        tab.screenshot(path=str(a.png))
        browser.close()


if __name__ == "__main__":
    main()
