"""The live map in a real headless Chromium (the system's, driven by Playwright; Playwright downloads none).

with map_page("http://127.0.0.1:8080/") as page:
    page.wait_for_function("window.magfuse.received > 10")
    page.screenshot(path="out/live-map.png")
"""

from __future__ import annotations

import shutil
from collections.abc import Iterator
from contextlib import contextmanager

from magfuse.errors import UserError


def chromium() -> str:
    """The system Chromium (Debian's chromium package); one sentence when it is missing."""
    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    if exe is None:
        raise UserError("chromium is not installed (Debian: apt-get install chromium)")
    return exe


@contextmanager
def map_page(url: str, width: int = 1000, height: int = 680, timeout_s: float = 20.0) -> Iterator:
    """A Playwright page of the system Chromium, headless, opened on url once its layers have loaded."""
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        raise UserError("the live map's browser check needs Playwright: pip install 'magfuse[dev]'") from None
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=chromium(), headless=True, args=["--no-sandbox"])
        try:
            page = browser.new_page(viewport={"width": width, "height": height})
            page.set_default_timeout(timeout_s * 1000)
            page.goto(url)
            page.wait_for_function("window.magfuse && window.magfuse.layers !== null")
            yield page
        finally:
            browser.close()
