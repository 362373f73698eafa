"""Make docs/dashboard.png, the first view a new user gets, or a gallery of first views.

The dashboard as ``serve`` starts it (paper-simulation, nothing compared or pinned), the page at
a 1280 x 800 laptop size, a few seconds after it opened and started playing at x1. With
``--gallery DIR``: every shipped preset (presets/*.toml) at 1280 x 800, 1920 x 1080 and
2560 x 1440, as DIR/PRESET-WIDTHxHEIGHT.png, to look at the first view of each.

Usage: python scripts/screenshot.py [--out docs/dashboard.png] [--seconds 8] [--size 1280x800]
           [--preset paper-simulation] [--compare none | PRESET]
       python scripts/screenshot.py --gallery DIR [--seconds 3] [--sizes 1280x800,1920x1080]
           [--presets paper-simulation,square-arm]
Needs playwright (python) and /usr/bin/chromium (``apt-get install chromium``; never
``playwright install``). Runs from a checkout, with or without the package installed.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

GALLERY_SIZES = ("1280x800", "1920x1080", "2560x1440")
#: After the page shows its GUI: time for the panels to dock and the view to be framed for the
#: canvas (the tab reports its canvas, the server frames it), and the last frames to arrive, s.
SETTLE_S = 3.0


def _size(text: str) -> tuple[int, int]:
    width, height = (int(v) for v in text.lower().split("x"))
    return width, height


def shoot(browser, preset_name: str, shots: list[tuple[tuple[int, int], Path]], seconds: float,
          compare: str = "none") -> None:
    """Start the dashboard on a built-in preset (as ``serve --preset`` does) and take each
    ``(size, path)`` shot in a new tab of that size, the first once the run reached ``seconds``."""
    from app.gui.dashboard import Dashboard
    from app.runtime.origin import start_server
    from devtools.chromium import open_dashboard
    from handeye_core.presets import load_builtin

    server = start_server("127.0.0.1", 0, verbose=False)
    with tempfile.TemporaryDirectory() as tmp:
        dash = Dashboard(server, load_builtin(preset_name), preset_name, Path(tmp),
                         autoplay=False)
        dash.start()
        try:
            for i, ((width, height), path) in enumerate(shots):
                # No cap on WebGL's frame rate: the picture is the page as a user sees it.
                page = open_dashboard(browser, server.get_port(), width, height, webgl_hz=None)
                if i == 0 and compare != "none":  # as if chosen in the Compare & tune tab
                    dash.compare.choose(f"{compare} (built-in)", None)
                # The first tab plays the run from t = 0 by itself (after the preparation).
                end = time.monotonic() + 120.0
                until = min(seconds, dash.editor.preset.scenario.duration_s - 0.1)
                while dash.runner.view().t < until and time.monotonic() < end:
                    time.sleep(0.1)
                # Hide toasts (the "Software WebGL" one in headless Chromium) for the picture.
                page.add_style_tag(
                    content=".mantine-Notifications-root {display: none !important}")
                time.sleep(SETTLE_S)
                path.parent.mkdir(parents=True, exist_ok=True)
                page.screenshot(path=str(path))
                page.close()
                print(f"wrote {path}", flush=True)
        finally:
            dash.stop()
            server.stop()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "dashboard.png")
    parser.add_argument("--seconds", type=float, default=None,
                        help="seconds of run (at x1, as the first view plays) before the shot "
                             "(default 8, in a gallery 3)")
    parser.add_argument("--size", default="1280x800", help="browser window WIDTHxHEIGHT")
    parser.add_argument("--preset", default="paper-simulation")
    parser.add_argument("--compare", default="none",
                        help="a comparison preset drawn as the ghost (default none: the first "
                             "view has none)")
    parser.add_argument("--gallery", type=Path, default=None,
                        help="a folder: every shipped preset at every --sizes instead")
    parser.add_argument("--sizes", default=",".join(GALLERY_SIZES),
                        help="the gallery's window sizes, comma-separated WIDTHxHEIGHT")
    parser.add_argument("--presets", default="",
                        help="the gallery's presets, comma-separated (default: all shipped)")
    args = parser.parse_args()
    from playwright.sync_api import sync_playwright

    from devtools.chromium import launch

    with sync_playwright() as p:
        browser = launch(p)
        try:
            if args.gallery is None:
                shoot(browser, args.preset, [(_size(args.size), args.out)],
                      8.0 if args.seconds is None else args.seconds, args.compare)
            else:
                names = ([n for n in args.presets.split(",") if n] or
                         sorted(f.stem for f in (ROOT / "presets").glob("*.toml")))
                sizes = [_size(s) for s in args.sizes.split(",")]
                for name in names:
                    shots = [((w, h), args.gallery / f"{name}-{w}x{h}.png") for w, h in sizes]
                    shoot(browser, name, shots, 3.0 if args.seconds is None else args.seconds)
        finally:
            browser.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
