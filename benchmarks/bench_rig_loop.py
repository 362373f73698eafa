"""The rig loop's period and jitter: on a thread of the page's process (the old rig) against its
own process (proc.py), at 25 Hz and 125 Hz, with the rig page open in headless Chromium, armed and
moving (the camera image, the charts and the 3D scene streaming at the page's 15 Hz).

Prints, per mode and rate: the period p50 / p99 and the jitter |period - frame period| p50 / p99
(ms) over ``--seconds`` of armed running, and the number of periods. The simulated camera and arm
are used (paper-simulation with the frame period of the rate and the substeps that keep the
law's 1 ms step); the deadline margin is set long so that no late frame stops a measurement.

Usage: python benchmarks/bench_rig_loop.py [--seconds 10] [--rates 25 125] [--no-browser]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from devtools.chromium import launch, new_page  # noqa: E402
from handeye_core.presets import load_builtin  # noqa: E402
from app.rig.cameras import SimCamera  # noqa: E402
from app.rig.robots import SimRobot  # noqa: E402
from app.rig.loop import RigLoop, timing_of  # noqa: E402
from app.rig.page import RigPage  # noqa: E402
from app.rig.proc import RigProcess  # noqa: E402
from app.server.origin import start_server  # noqa: E402

REDRAW_S = 1.0 / 15.0


def preset_for(rate_hz: float):
    frame = 1.0 / rate_hz
    return load_builtin("paper-simulation", {"camera.frame_period_s": frame,
                                             "controller.substeps": round(frame / 0.001),
                                             "rig.deadline_margin_s": 5.0})


def periods_of(loop: RigLoop | RigProcess) -> np.ndarray:
    """The periods the loop has kept (both classes keep the last loop.PERIODS_KEPT)."""
    with loop._lock:
        return np.asarray(loop.periods)


def measure(mode: str, rate_hz: float, seconds: float, browser) -> dict[str, float]:
    p = preset_for(rate_hz)
    if mode == "thread":
        robot = SimRobot(p)
        loop = RigLoop(p, SimCamera(p, robot), robot)
        loop.start()
    else:
        loop = RigProcess(p, "sim", "sim")
        loop.start()
    server = start_server("127.0.0.1", 0, (), label="bench", verbose=False)
    quit = threading.Event()
    page = RigPage(server, loop, p, "bench", Path(tempfile.mkdtemp()))

    def redraw() -> None:
        while not quit.wait(REDRAW_S):
            page.update()

    drawer = threading.Thread(target=redraw, daemon=True)
    drawer.start()
    tab = None
    try:
        if browser is not None:
            tab = new_page(browser, webgl_hz=None, viewport={"width": 1500, "height": 900})
            tab.goto(f"http://127.0.0.1:{server.get_port()}")
            tab.set_default_timeout(60_000)
            arm = tab.get_by_role("button", name="Arm", exact=True)
            arm.wait_for()
            time.sleep(1.0)
            end = time.monotonic() + 20.0
            while not loop.armed and time.monotonic() < end:  # Arm as a user would
                arm.click()
                time.sleep(0.3)
        else:
            time.sleep(1.0)
            end = time.monotonic() + 20.0
            while loop.arm() and time.monotonic() < end:
                time.sleep(0.1)
        if not loop.armed:
            raise RuntimeError(f"{mode} {rate_hz} Hz: the rig did not arm")
        time.sleep(0.5)
        t0 = time.monotonic()
        time.sleep(seconds)
        a = periods_of(loop)
        n = int(round((time.monotonic() - t0) * rate_hz))
        a = a[-min(n, len(a)):]  # the periods of the measured span
        if not loop.armed:
            raise RuntimeError(f"{mode} {rate_hz} Hz: stopped while measuring: "
                               f"{loop.stops.all()[-1].reason}")
        return timing_of(a, p.frame_dt_s)
    finally:
        quit.set()
        drawer.join(2.0)
        if tab is not None:
            tab.close()
        loop.close("benchmark done")
        server.stop()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--rates", type=float, nargs="+", default=[25.0, 125.0])
    ap.add_argument("--no-browser", action="store_true")
    args = ap.parse_args()
    pw = browser = None
    if not args.no_browser:
        from playwright.sync_api import sync_playwright

        pw = sync_playwright().start()
        browser = launch(pw)
    try:
        print(f"{'mode':8} {'rate':>6} {'period p50':>11} {'p99':>7} {'jitter p50':>11} "
              f"{'p99':>7} {'n':>6}   (ms)")
        for rate in args.rates:
            for mode in ("thread", "process"):
                r = measure(mode, rate, args.seconds, browser)
                print(f"{mode:8} {rate:5.0f}Hz {1000 * r['period_p50']:11.2f} "
                      f"{1000 * r['period_p99']:7.2f} {1000 * r['jitter_p50']:11.2f} "
                      f"{1000 * r['jitter_p99']:7.2f} {int(r['n']):6d}", flush=True)
    finally:
        if browser is not None:
            browser.close()
        if pw is not None:
            pw.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
