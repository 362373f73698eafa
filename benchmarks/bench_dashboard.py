"""Figures of the dashboard against its targets, with one headless Chromium tab connected.

Prints: scene update rate at x1 (target >= 20 Hz); whether the simulation keeps real time at x1
with dt = 1 ms; the achieved speed at x10, x20, x50 and x100 of real time (target: x10 or more);
the server process's CPU use at x1 (target < 30 % of one core); and the latency from a gain typed
in the browser (Enter pressed) to the simulation stepping with it (target < 200 ms), plus the
server-side part of it (publish -> sim). Then the same x1 and x10 figures with a comparison run
(``--compare``, default ibvs-circle) stepped in lockstep. Last, the response analysis at x1: a
pinned reference re-run in lockstep with both other runs, 20 live changes marked on the charts,
and the chart data sent per push; the render thread's drawing cost per frame, plain and with the
pinned reference and the comparison (what each part of a frame costs, at a fixed state). It ends
with a summary of the figures in docs/speed.md: server CPU at x1, scene updates/s (plain; pinned +
compared), the browser-typed gain latency, and the "dashboard at x100 with one browser tab
connected: keeps real time" (simulated seconds per wall second).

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

from devtools.chromium import launch, open_dashboard  # noqa: E402
from app.gui.dashboard import FRUSTUM_IMAGE, Dashboard  # noqa: E402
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


def frame_cost(dash: Dashboard, repeats: int = 20) -> dict[str, float]:
    """Median ms of each part of one render-thread frame at the current state (run paused), and
    their mean per frame at the render loop's cadence (charts and panel image every plot_every-th
    frame, the frustum's picture every frustum_every-th)."""
    def med(f) -> float:
        out = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            f()
            out.append(1000 * (time.perf_counter() - t0))
        return statistics.median(out)

    view = dash.runner.view(dash.window_s, max_rows=800)
    parts = {
        "view": med(lambda: dash.runner.view(dash.window_s, max_rows=800)),
        "key": med(lambda: dash.view_key(view)),
        "scene": med(lambda: dash.scene.update(view, None)),
        "panel image": med(lambda: dash.image_of(view)),
        "frustum image": med(lambda: dash.image_of(view, *FRUSTUM_IMAGE)),
        "charts+table": med(lambda: dash.live.update(view)),
    }
    parts["per frame"] = (parts["view"] + parts["key"] + parts["scene"]
                          + (parts["panel image"] + parts["charts+table"]) / dash.plot_every
                          + parts["frustum image"] / dash.frustum_every)
    return parts


def show_cost(label: str, c: dict[str, float]) -> None:
    print(f"drawing cost per frame, {label}: {c['per frame']:.2f} ms mean ("
          + ", ".join(f"{k} {v:.2f}" for k, v in c.items() if k != "per frame") + " ms each)")


def latency_browser(dash: Dashboard, page, repeats: int = 5) -> list[float]:
    """ms from Enter in the browser's k0 box to the sim stepping with the value."""
    for tab in ("Gains", "X axis", "NLSEF"):  # k0 is in the X axis's NLSEF block
        page.get_by_role("tab", name=tab, exact=True).click()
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
                browser = launch(pw)
                page = open_dashboard(browser, server.get_port(), 1500, 900, timeout_ms=60_000,
                                      webgl_hz=None)
            print(f"preset {args.preset}: dt = {preset.sim.dt_s * 1000:g} ms, frame period "
                  f"{preset.frame_dt_s * 1000:g} ms; browser tab: {'no' if page is None else 'yes'}")
            summary: dict[str, str] = {}
            x1 = measure(dash, 1.0, args.seconds)
            summary["server CPU at x1"] = f"{x1['cpu']:.1f} % of one core (target < 30)"
            summary["scene updates/s, plain, x1"] = f"{x1['render_hz']:.1f} (target >= 20)"
            print(f"x1:   scene updates {x1['render_hz']:.1f} Hz (target >= 20); sim speed "
                  f"x{x1['speed']:.3f} ({'keeps' if x1['speed'] > 0.98 else 'does NOT keep'} real "
                  f"time); server CPU {x1['cpu']:.1f} % of one core (target < 30)")
            for speed in (10.0, 20.0, 50.0, 100.0):
                m = measure(dash, speed, args.seconds)
                print(f"x{speed:g}: achieved x{m['speed']:.1f}; scene {m['render_hz']:.1f} Hz; "
                      f"server CPU {m['cpu']:.1f} %")
                if speed == 100.0:
                    keeps = m["speed"] >= 0.98 * speed
                    summary["x100 with one browser tab" if page is not None else
                            "x100 with no tab"] = (
                        f"{m['speed']:.1f} simulated s per wall s: "
                        f"{'keeps' if keeps else 'does NOT keep'} real time x100 "
                        f"(scene {m['render_hz']:.1f} Hz)")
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
                summary["gain typed in the browser -> sim, playing"] = (
                    f"median {statistics.median(lat):.0f} ms, max {max(lat):.0f} ms "
                    "(target < 200)")
                dash.runner.pause()
                time.sleep(0.5)
                lat = latency_browser(dash, page)
                print(f"gain typed in the browser -> sim, paused (no scene redraws): median "
                      f"{statistics.median(lat):.0f} ms, max {max(lat):.0f} ms")
            dash.runner.pause()
            time.sleep(0.3)
            plain_cost = frame_cost(dash)
            show_cost("plain", plain_cost)
            dash.runner.play()
            dash.runner.set_compared(load_builtin(args.compare).controller, args.compare)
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
            summary["scene updates/s, pinned + compared, x1"] = f"{m['render_hz']:.1f} (target >= 20)"
            dash.runner.pause()
            time.sleep(0.3)
            both = frame_cost(dash)
            show_cost("pinned + compared", both)
            summary["drawing cost per frame, plain / pinned + compared"] = (
                f"{plain_cost['per frame']:.2f} / {both['per frame']:.2f} ms")
            print("\nsummary (the table in docs/speed.md):")
            for k, v in summary.items():
                print(f"  {k}: {v}")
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
