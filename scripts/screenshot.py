"""Make docs/dashboard.png: the first view a new user gets, in headless Debian Chromium.

The dashboard as ``serve`` starts it (paper-simulation, nothing compared or pinned), the page at
a 1280 x 800 laptop size, a few seconds after it opened and started playing at x1.

Usage: python scripts/screenshot.py [--out docs/dashboard.png] [--seconds 8] [--size 1280x800]
       [--compare none | PRESET]
Needs playwright (python) and /usr/bin/chromium (never `playwright install`).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import viser

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from devtools.chromium import CHROMIUM, CHROMIUM_ARGS  # noqa: E402
from app.gui.dashboard import Dashboard  # noqa: E402
from handeye_core.presets import load_builtin  # noqa: E402



def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "dashboard.png")
    parser.add_argument("--seconds", type=float, default=8.0,
                        help="seconds of run (at x1, as the first view plays) before the shot")
    parser.add_argument("--size", default="1280x800", help="browser window WIDTHxHEIGHT")
    parser.add_argument("--preset", default="paper-simulation")
    parser.add_argument("--compare", default="none",
                        help="a comparison preset drawn as the ghost (default none: the first "
                             "view has none)")
    args = parser.parse_args()
    from playwright.sync_api import sync_playwright

    width, height = (int(v) for v in args.size.split("x"))
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    with tempfile.TemporaryDirectory() as tmp:
        dash = Dashboard(server, load_builtin(args.preset), args.preset, Path(tmp), autoplay=False)
        dash.start()
        try:
            with sync_playwright() as p:
                browser = p.chromium.launch(executable_path=str(CHROMIUM), args=list(CHROMIUM_ARGS))
                page = browser.new_page(viewport={"width": width, "height": height})
                page.goto(f"http://127.0.0.1:{server.get_port()}")
                page.get_by_role("button", name="Play", exact=True).wait_for(timeout=30_000)
                if args.compare != "none":  # as if chosen in the Compare & tune tab
                    dash.compare.choose(f"{args.compare} (built-in)", None)
                # The first tab plays the run from t = 0 by itself (after the preparation).
                while dash.runner.view().t < args.seconds:
                    time.sleep(0.1)
                # Hide toasts (the "Software WebGL" one in headless Chromium) for the picture.
                page.add_style_tag(content=".mantine-Notifications-root {display: none !important}")
                time.sleep(2.0)  # let the last frames reach the browser
                args.out.parent.mkdir(parents=True, exist_ok=True)
                page.screenshot(path=str(args.out))
                browser.close()
        finally:
            dash.stop()
            server.stop()
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
