"""Make docs/dashboard.png, the first view a new user gets, or a gallery of first views.

The dashboard as ``serve`` starts it (paper-simulation, nothing compared or pinned), the page at
a 1280 x 800 laptop size, a few seconds after it opened and started playing at x1. With
``--gallery DIR``: every shipped preset (presets/*.toml) at 1280 x 800, 1920 x 1080 and
2560 x 1440, as DIR/PRESET-WIDTHxHEIGHT.png, to look at the first view of each (one dashboard,
one tab per size; each preset after the first loaded as the Presets tab does).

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


def _wait_for_run(dash, seconds: float) -> None:
    """Until the run has played ``seconds`` (at most its duration; 120 s wall at most)."""
    until = min(seconds, dash.editor.preset.scenario.duration_s - 0.1)
    end = time.monotonic() + 120.0
    while dash.runner.view().t < until and time.monotonic() < end:
        time.sleep(0.1)


def _shot(page, path: Path) -> None:
    # Hide toasts (the "Software WebGL" one in headless Chromium) for the picture.
    page.add_style_tag(content=".mantine-Notifications-root {display: none !important}")
    path.parent.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(path))
    print(f"wrote {path}", flush=True)


def shoot(browser, names: list[str], sizes: list[tuple[int, int]], folder: Path | None,
          seconds: float, out: Path | None = None, compare: str = "none") -> None:
    """Start the dashboard on the built-in preset ``names[0]`` (as ``serve --preset`` does), open
    a tab of each size, and shoot each tab once the run reached ``seconds``: into ``out`` (one
    preset, one size) or as ``folder/NAME-WxH.png``. Each further preset is loaded as the Presets
    tab's Load does, which frames every tab's view for it as a first view is."""
    from app.gui.dashboard import Dashboard
    from app.server.origin import start_server
    from devtools.chromium import open_dashboard
    from handeye_core.presets import load_builtin

    server = start_server("127.0.0.1", 0, verbose=False)
    with tempfile.TemporaryDirectory() as tmp:
        dash = Dashboard(server, load_builtin(names[0]), names[0], Path(tmp), autoplay=False)
        dash.start()
        try:
            # One tab: WebGL at its own rate. Several: capped (devtools.chromium), or software
            # WebGL in a few tabs at once starves this machine's cores and the pages never load.
            hz = None if len(sizes) == 1 else 2.0
            pages = [open_dashboard(browser, server.get_port(), w, h, webgl_hz=hz,
                                    timeout_ms=120_000) for w, h in sizes]
            if compare != "none":  # as if chosen in the Compare & tune tab
                dash.compare.choose(f"{compare} (built-in)", None)
            for i, name in enumerate(names):
                if i:
                    dash.editor.replace(load_builtin(name), name)
                    dash.runner.play()  # Load leaves the new run paused at t = 0
                # The first tab plays the run from t = 0 by itself (after the preparation).
                _wait_for_run(dash, seconds)
                time.sleep(SETTLE_S)
                for (w, h), page in zip(sizes, pages):
                    _shot(page, out if out is not None else folder / f"{name}-{w}x{h}.png")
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
                        help="a preset drawn as the compared run (default none: the first "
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
                shoot(browser, [args.preset], [_size(args.size)], None,
                      8.0 if args.seconds is None else args.seconds, args.out, args.compare)
            else:
                names = ([n for n in args.presets.split(",") if n] or
                         sorted(f.stem for f in (ROOT / "presets").glob("*.toml")))
                shoot(browser, names, [_size(s) for s in args.sizes.split(",")], args.gallery,
                      3.0 if args.seconds is None else args.seconds)
        finally:
            browser.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
