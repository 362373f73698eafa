"""Figures of the dashboard against the issue's targets, with one headless Chromium tab connected.

Prints: scene update rate at x1 (target >= 20 Hz); whether the simulation keeps real time at x1
with dt = 1 ms; the achieved speed at x10, x20, x50 and x100 of real time (target: x10 or more);
the server process's CPU use at x1 (target < 30 % of one core); and the latency from a gain typed
in the browser (Enter pressed) to the simulation stepping with it (target < 200 ms), plus the
server-side part of it (publish -> sim). Then the same x1 and x10 figures with a comparison run
(``--compare``, default ibvs-circle) stepped in lockstep. Last, the response analysis at x1: a
pinned reference re-run in lockstep with both other runs, 20 live changes marked on the charts,
and the chart data sent per push.

Usage: python benchmarks/bench_dashboard.py [--seconds 5] [--no-browser] [--preset NAME]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import viser

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from devtools.chromium import CHROMIUM, CHROMIUM_ARGS  # noqa: E402
from app.gui.dashboard import Dashboard  # noqa: E402
from handeye_core.params import Preset  # noqa: E402
from handeye_core.presets import load_builtin  # noqa: E402



def measure(dash: Dashboard, speed: float, seconds: float) -> dict[str, float]:
    """Run at ``speed`` for ``seconds`` of wall time: render rate, achieved speed, CPU share."""
    dash.runner.set_speed(speed)
    dash.runner.play()
    time.sleep(0.5)  # settle
    r0, t0, w0, c0 = dash.render_count, dash.runner.view().t, time.monotonic(), time.process_time()
    time.sleep(seconds)
    r1, t1, w1, c1 = dash.render_count, dash.runner.view().t, time.monotonic(), time.process_time()
    wall = w1 - w0
    return {"render_hz": (r1 - r0) / wall, "speed": (t1 - t0) / wall, "cpu": 100 * (c1 - c0) / wall}


def latency_server(dash: Dashboard, repeats: int = 20) -> float:
    """Median ms from PresetEditor.change (what a callback does) to the sim stepping with it."""
    out = []
    for i in range(repeats):
        value = 50.0 + i
        start = time.perf_counter()
        dash.editor.change({"controller.x.k0": value})
        while dash.runner.sim.preset.controller.x.k0 != value:
            time.sleep(0.0005)
        out.append(1000 * (time.perf_counter() - start))
    return statistics.median(out)


def latency_browser(dash: Dashboard, page, repeats: int = 5) -> list[float]:
    """ms from Enter in the browser's k0 box to the sim stepping with the value."""
    box = page.locator(f'[id="{dash.gains.controls["controller.x.k0"].handles[0]._impl.uuid}"]')
    out = []
    for i in range(repeats):
        value = 200.0 + i
        box.fill(str(value), force=True)
        start = time.perf_counter()
        box.press("Enter")
        while dash.runner.sim.preset.controller.x.k0 != value:
            time.sleep(0.001)
            if time.perf_counter() - start > 10:
                raise RuntimeError("the typed gain never reached the simulation")
        out.append(1000 * (time.perf_counter() - start))
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=5.0, help="wall seconds per measurement")
    parser.add_argument("--no-browser", action="store_true", help="measure without a tab")
    parser.add_argument("--preset", default="paper-simulation")
    parser.add_argument("--compare", default="ibvs-circle",
                        help="built-in preset whose controller runs as the comparison")
    args = parser.parse_args()
    preset = load_builtin(args.preset)
    # A long run, so no measurement is cut short by the scenario ending (which pauses).
    data = preset.model_dump()
    data["scenario"]["duration_s"] = 36000.0
    preset = Preset.model_validate(data)
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    with tempfile.TemporaryDirectory() as tmp:
        dash = Dashboard(server, preset, args.preset, Path(tmp), autoplay=False)
        dash.start()
        pw = browser = page = None
        try:
            if not args.no_browser:
                from playwright.sync_api import sync_playwright

                pw = sync_playwright().start()
                browser = pw.chromium.launch(executable_path=str(CHROMIUM), args=list(CHROMIUM_ARGS))
                page = browser.new_page(viewport={"width": 1500, "height": 900})
                page.goto(f"http://127.0.0.1:{server.get_port()}")
                page.get_by_role("button", name="Play", exact=True).wait_for(timeout=60_000)
            print(f"preset {args.preset}: dt = {preset.sim.dt_s * 1000:g} ms, frame period "
                  f"{preset.frame_dt_s * 1000:g} ms; browser tab: {'no' if page is None else 'yes'}")
            x1 = measure(dash, 1.0, args.seconds)
            print(f"x1:   scene updates {x1['render_hz']:.1f} Hz (target >= 20); sim speed "
                  f"x{x1['speed']:.3f} ({'keeps' if x1['speed'] > 0.98 else 'does NOT keep'} real "
                  f"time); server CPU {x1['cpu']:.1f} % of one core (target < 30)")
            for speed in (10.0, 20.0, 50.0, 100.0):
                m = measure(dash, speed, args.seconds)
                print(f"x{speed:g}: achieved x{m['speed']:.1f}; scene {m['render_hz']:.1f} Hz; "
                      f"server CPU {m['cpu']:.1f} %")
            dash.runner.set_speed(1.0)
            print(f"gain -> sim (server side, publish to next step): median "
                  f"{latency_server(dash):.1f} ms")
            if page is not None:
                start = time.perf_counter()
                page.evaluate("1 + 1")
                busy = 1000 * (time.perf_counter() - start)
                print(f"browser round trip for a no-op script while playing: {busy:.0f} ms "
                      "(the browser's own load: software WebGL on this machine)")
                lat = latency_browser(dash, page)
                print(f"gain typed in the browser -> sim, playing: median "
                      f"{statistics.median(lat):.0f} ms, max {max(lat):.0f} ms (target < 200)")
                dash.runner.pause()
                time.sleep(0.5)
                lat = latency_browser(dash, page)
                print(f"gain typed in the browser -> sim, paused (no scene redraws): median "
                      f"{statistics.median(lat):.0f} ms, max {max(lat):.0f} ms")
            dash.runner.set_ghost(load_builtin(args.compare).controller, args.compare)
            for speed in (1.0, 10.0):
                m = measure(dash, speed, args.seconds)
                print(f"with a comparison run ({args.compare}) x{speed:g}: achieved "
                      f"x{m['speed']:.3f}; scene {m['render_hz']:.1f} Hz; server CPU "
                      f"{m['cpu']:.1f} %")
            dash.runner.set_speed(1.0)
            dash.runner.play()
            time.sleep(1.0)
            dash.runner.apply_and_restart()  # pin the run so far, re-run it beside the live one
            time.sleep(1.0)
            for i in range(20):  # 20 live changes, marked on the charts
                dash.editor.change({"controller.x.k0": 60.0 + i, "controller.y.b1": 10.0 + i})
                time.sleep(0.1)
            m = measure(dash, 1.0, args.seconds)
            window = sum(a.nbytes for h in (dash.live.error_plot, dash.live.u_plot) for a in h.data)
            full = sum(a.nbytes for h in (dash.live.full_error, dash.live.full_u) for a in h.data)
            print(f"with a pinned reference and a comparison run, {len(dash.runner.view().changes)}"
                  f" changes marked, x1: achieved x{m['speed']:.3f}; scene {m['render_hz']:.1f} "
                  f"Hz; server CPU {m['cpu']:.1f} %; chart data {window / 1024:.0f} KB per chart "
                  f"push ({dash.render_hz / dash.plot_every:.1f} Hz), full-run charts "
                  f"{full / 1024:.0f} KB per push (at most 1 Hz)")
        finally:
            if browser is not None:
                browser.close()
            if pw is not None:
                pw.stop()
            dash.stop()
            server.stop()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
