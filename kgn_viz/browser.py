"""Launching Debian's chromium through Playwright (tests, screenshots, benchmarks).

Never a downloaded browser build: the system chromium, with the flags this closed network
needs (without the background-networking ones chromium keeps dialling out and failing).
"""

from __future__ import annotations

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = (
    "--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
    "--disable-sync", "--no-first-run",
)


def launch_chromium(playwright):
    """A headless chromium Browser from a ``sync_playwright()`` context."""
    return playwright.chromium.launch(executable_path=CHROMIUM, args=list(CHROMIUM_ARGS), headless=True)
