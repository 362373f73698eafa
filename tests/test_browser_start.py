"""The first start in a real browser: ``serve`` with an empty kernel cache, the page opened at once.

The run must not wait for numba: the page plays by itself while it says the simulation is being
compiled (with an estimate, and that it runs interpreted meanwhile), the terminal then prints a
"ready" line and the page stops saying it. A fresh NUMBA_CACHE_DIR makes the compile real (no
stand-in): the arm preset is used because its kernel takes longest, so a page that takes a few
seconds to come up under load still meets the preparing state.
"""

from __future__ import annotations

import os
import re
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from devtools.chromium import new_page
from helpers import browser_marks, wait_for

pytestmark = browser_marks()

REPO = Path(__file__).resolve().parent.parent


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture()
def cold_server(tmp_path):
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba"), PYTHONUNBUFFERED="1")
    port = _free_port()
    proc = subprocess.Popen([sys.executable, "-m", "app.cli", "serve", "--port", str(port),
                             "--preset", "square-arm", "--presets-dir", str(tmp_path / "presets")],
                            cwd=REPO,
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines: list[str] = []

    def read() -> None:
        for line in proc.stdout:
            lines.append(line)

    threading.Thread(target=read, daemon=True).start()
    try:
        yield proc, lines, port
    finally:
        proc.terminate()
        proc.wait(20)


def test_page_plays_while_preparing_then_says_ready(cold_server, browser):
    proc, lines, port = cold_server
    page = new_page(browser, viewport={"width": 1280, "height": 800})
    try:
        # Every status text the page ever shows, recorded in the page itself (no polling gap).
        page.add_init_script("""
            window.__seen = [];
            new MutationObserver(() => {
              for (const el of document.querySelectorAll('p, div')) {
                const t = el.innerText || '';
                if (t.startsWith('t = ') && !window.__seen.includes(t)) window.__seen.push(t);
              }
            }).observe(document, {subtree: true, childList: true, characterData: true});
        """)
        # Opened at once: retried until the server answers (as a browser opened with the command).
        def opened() -> bool:
            assert proc.poll() is None, "".join(lines)
            try:
                page.goto(f"http://127.0.0.1:{port}")
                return True
            except Exception:
                return False

        wait_for(opened, 120, "the server to answer")
        status = page.locator("text=/t = \\d+\\.\\d s/").first
        status.wait_for(timeout=120_000)
        wait_for(lambda: re.search(r"t = (\d+\.\d) s", status.inner_text())
                 and float(re.search(r"t = (\d+\.\d) s", status.inner_text()).group(1)) > 0.0,
                 180, "the run to play by itself")
        seen = page.evaluate("window.__seen")
        preparing = [t for t in seen if "preparing the simulation" in t]
        assert preparing, f"the page never said it was preparing: {seen[:5]}"
        assert re.search(r"first run only, about \d+ s", preparing[0])
        assert "runs interpreted meanwhile" in preparing[0]
        # It moved before the compile ended: a line with t > 0 that still says "preparing".
        moving = [t for t in preparing
                  if float(re.search(r"t = (\d+\.\d) s", t).group(1)) > 0.0]
        assert moving, f"the run waited for the compile: {preparing[:3]}"
        wait_for(lambda: any("ready" in x for x in lines), 180, "the terminal's ready line")
        ready = next(x for x in lines if "ready" in x)
        assert "compiled, first run only" in ready
        wait_for(lambda: page.get_by_text("preparing the simulation").count() == 0, 30,
                 "the preparing line to go")
        # The bar goes with the line (both are set by one show_preparation, the bar first).
        wait_for(lambda: page.get_by_role("progressbar").count() == 0
                 or not page.get_by_role("progressbar").first.is_visible(), 5,
                 "the progress bar to go with the preparing line")
        t_ready = float(re.search(r"t = (\d+\.\d) s", status.inner_text()).group(1))
        wait_for(lambda: float(re.search(r"t = (\d+\.\d) s", status.inner_text()).group(1))
                 > t_ready, 60, "the run to go on, compiled")
    finally:
        page.close()
