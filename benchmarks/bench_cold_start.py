"""The dashboard's first start, as a new user meets it: `serve`, the page opened at once, the time
to the first moving frame (targets: 5 s with an empty kernel cache, 2 s with a warm one).

Starts ``handeye-dashboard serve --port 0`` in a child process with NUMBA_CACHE_DIR pointing at a
fresh, empty folder (cold: numba compiles), opens the page in headless Chromium the moment the URL
line is printed, and reads the page's status line until its clock shows t > 0 (the first moving
frame), and on until the terminal's ready line. Then, with every other kernel compiled into that
folder too (what the rest of a first session leaves there), the same again (warm: numba loads its
cache). The browser is started, and the new tab made, before each clock starts: a user's browser
is open already. Prints, per run:
seconds from the process start to the URL line, to the page's opening, to the page's "preparing"
line (if seen), to the terminal's "ready" line, and to the first moving frame, and the first moving
frame's seconds from the page's opening (the target's measure); and the load average (the machine may be
shared: figures under load are not the quiet machine's). Last, the floor: how long a bare viser
page (one text, counted up by a thread) takes from navigation to its first moving clock in the
same browser, which no dashboard can beat.

Usage: python benchmarks/bench_cold_start.py [--runs 1] [--preset paper-simulation]
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from devtools.chromium import launch  # noqa: E402

_URL = re.compile(r"handeye dashboard: http://127\.0\.0\.1:(\d+)")
_CLOCK = re.compile(r"t = (\d+\.\d) s")
_WATCH = """window.__prep = 0; new MutationObserver(() => { if (window.__prep) return;
  for (const el of document.querySelectorAll('p'))
    if ((el.innerText || '').startsWith('t = ') && el.innerText.includes('preparing'))
      { window.__prep = Date.now(); return; } }).observe(document,
  {subtree: true, childList: true, characterData: true});"""
_STATUS = """() => { const p = [...document.querySelectorAll('p')].find(
    e => (e.innerText || '').startsWith('t = ')); return p ? p.innerText : null; }"""


def wait_until_moving(page, end: float) -> bool:
    """Poll the page's clock (the first paragraph starting "t = ") until it shows t > 0; False
    if ``end`` (time.monotonic()) comes first."""
    while time.monotonic() < end:
        try:
            text = page.evaluate(_STATUS)
        except Exception:  # the page is still loading
            text = None
        m = _CLOCK.search(text or "")
        if m and float(m.group(1)) > 0.0:
            return True
        time.sleep(0.02)
    return False


def one_start(cache: str, preset: str, browser, timeout_s: float = 180.0) -> dict[str, float]:
    """Seconds from `serve`'s start to its URL line, the page's preparing line, the ready line
    and the first moving frame."""
    env = dict(os.environ, NUMBA_CACHE_DIR=cache, PYTHONUNBUFFERED="1")
    # The browser is open already (a user's is): its new tab is made before the clock starts.
    page = browser.new_page(viewport={"width": 1280, "height": 800})
    page.add_init_script(_WATCH)  # notes when the page first says "preparing"
    with tempfile.TemporaryDirectory() as presets:
        t0, wall0 = time.monotonic(), time.time()
        proc = subprocess.Popen([sys.executable, "-m", "app.cli", "serve", "--port", "0",
                                 "--preset", preset, "--presets-dir", presets], cwd=ROOT, env=env,
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        marks: dict[str, float] = {}
        port: list[int] = []
        got_port = threading.Event()

        def read() -> None:
            for line in proc.stdout:
                m = _URL.search(line)
                if m and not port:
                    marks["url"] = time.monotonic() - t0
                    port.append(int(m.group(1)))
                    got_port.set()
                if "ready" in line and "ready" not in marks:
                    marks["ready"] = time.monotonic() - t0

        threading.Thread(target=read, daemon=True).start()
        try:
            if not got_port.wait(timeout_s):
                raise RuntimeError("serve printed no URL")
            marks["page"] = time.monotonic() - t0  # the page is opened
            page.goto(f"http://127.0.0.1:{port[0]}")
            end = t0 + timeout_s
            if wait_until_moving(page, end):
                marks["moving"] = time.monotonic() - t0
                marks["moving from page"] = marks["moving"] - marks["page"]
            # The run moves before the compile ends (it steps interpreted meanwhile): wait for
            # the ready line, so the compiled kernel is in the cache for the warm start.
            while "ready" not in marks and time.monotonic() < end and proc.poll() is None:
                time.sleep(0.05)
            seen = page.evaluate("window.__prep || 0")
            if seen:  # the page's clock (ms since the epoch) against ours
                marks["preparing"] = seen / 1000.0 - (wall0 + 0.0)
            page.close()
        finally:
            proc.terminate()
            proc.wait(10)
    return marks


def complete_cache(cache: str, preset: str) -> None:
    """Compile into ``cache`` what a first session leaves there besides the first run's kernel
    (``serve`` compiles it in the background once the first tab is up: every law, the batch
    kernels): the cold start is stopped once it is ready, before that is done."""
    code = ("from app.runtime.prepare import prepare_rest; "
            "from handeye_core.presets import load_builtin; "
            f"prepare_rest(load_builtin({preset!r}))")
    subprocess.run([sys.executable, "-c", code], cwd=ROOT, check=True,
                   env=dict(os.environ, NUMBA_CACHE_DIR=cache), stderr=subprocess.DEVNULL)


def bare_page_s(browser, loads: int = 3) -> list[float]:
    """Seconds from navigation to the first moving clock of a bare viser page (one text, counted
    up at 25 Hz by a thread): the floor this browser and machine put under any viser page."""
    import viser

    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    text = server.gui.add_markdown("t = 0.0 s")
    stop = threading.Event()

    def count() -> None:
        t = 0.0
        while not stop.wait(0.04):
            t += 0.04
            text.content = f"t = {t:.1f} s"

    threading.Thread(target=count, daemon=True).start()
    out = []
    try:
        for _ in range(loads):
            page = browser.new_page(viewport={"width": 1280, "height": 800})
            t0 = time.monotonic()
            page.goto(f"http://127.0.0.1:{server.get_port()}")
            wait_until_moving(page, t0 + 60.0)
            out.append(time.monotonic() - t0)
            page.close()
    finally:
        stop.set()
        server.stop()
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=1, help="cold + warm pairs")
    ap.add_argument("--preset", default="paper-simulation")
    args = ap.parse_args()
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = launch(p)
        for _ in range(args.runs):
            with tempfile.TemporaryDirectory() as cache:
                for kind in ("cold", "warm"):
                    if kind == "warm":  # every kernel in the cache, as after a first session
                        complete_cache(cache, args.preset)
                    load = os.getloadavg()[0]
                    m = one_start(cache, args.preset, browser)
                    figures = "  ".join(f"{k} {v:5.1f} s" for k, v in m.items())
                    print(f"{kind}: {figures}   (load average {load:.1f} at start, "
                          f"{os.getloadavg()[0]:.1f} at end, {os.cpu_count()} cores)", flush=True)
        floor = bare_page_s(browser)
        browser.close()
    print("floor: a bare viser page's clock moves "
          + ", ".join(f"{v:.1f}" for v in floor) + " s after navigation (this browser, this "
          "machine); add the URL line's time for the floor of a start")
    print("targets: first moving frame within 5 s cold, 2 s warm from opening the page (a quiet "
          "machine)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
