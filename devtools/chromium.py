"""How the project drives headless Chromium (screenshots, benchmarks, browser tests).

Debian's package (``apt-get install chromium``), never a browser downloaded by Playwright. The
flags keep it off this machine's closed network; WebGL still renders, in software.
"""

from __future__ import annotations

from pathlib import Path

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync")


def launch(playwright):
    """Debian's Chromium, headless, through a started Playwright (``sync_playwright().start()``)."""
    return playwright.chromium.launch(executable_path=str(CHROMIUM), args=list(CHROMIUM_ARGS))


def open_dashboard(browser, port: int, width: int = 1500, height: int = 900, *,
                   timeout_ms: float = 30_000, **context):
    """A new page on the dashboard at ``port``, once its GUI is up (the Play button shows).

    Toasts (e.g. "Software WebGL rendering detected") let mouse clicks through, so they never
    swallow a click meant for the control under them.
    """
    page = browser.new_page(viewport={"width": width, "height": height}, **context)
    page.goto(f"http://127.0.0.1:{port}")
    page.set_default_timeout(timeout_ms)
    page.get_by_role("button", name="Play", exact=True).wait_for(timeout=max(timeout_ms, 60_000))
    page.add_style_tag(content=".mantine-Notification-root { pointer-events: none !important; }")
    return page
