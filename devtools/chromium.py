"""How the project drives headless Chromium (screenshots, benchmarks, browser tests).

Debian's package (``apt-get install chromium``), never a browser downloaded by Playwright. The
flags keep it off this machine's closed network; WebGL still renders, in software.
"""

from __future__ import annotations

from pathlib import Path

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync")
