"""Launching Debian's chromium through Playwright (tests, screenshots, benchmarks).

Never a downloaded browser build: the system chromium, with the flags this closed network
needs (without the background-networking ones chromium keeps dialling out and failing).
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable

from playwright.sync_api import Page, sync_playwright

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = (
    "--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
    "--disable-sync", "--no-first-run",
)


def launch_chromium(playwright):
    """A headless chromium Browser from a ``sync_playwright()`` context."""
    return playwright.chromium.launch(executable_path=CHROMIUM, args=list(CHROMIUM_ARGS), headless=True)


def screenshot(url: str, out: str | Path, size: str = "1600x1000", prepare: Callable[[Page], None] | None = None,
               timeout_ms: int = 120_000) -> Path:
    """Open ``url`` in headless chromium at ``size`` ("WxH"), run ``prepare(page)`` (waits,
    clicks), save a PNG at ``out``; ``timeout_ms`` bounds the capture itself (software WebGL
    on a busy CPU can take a minute to settle a frame)."""
    w, h = (int(v) for v in size.split("x"))
    out = Path(out)
    with sync_playwright() as p:
        b = launch_chromium(p)
        try:
            page = b.new_page(viewport={"width": w, "height": h})
            page.goto(url)
            if prepare is not None:
                prepare(page)
            out.parent.mkdir(parents=True, exist_ok=True)
            page.screenshot(path=str(out), timeout=timeout_ms)
        finally:
            b.close()
    return out
