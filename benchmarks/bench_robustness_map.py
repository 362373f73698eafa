"""How soon the live Robustness map is up to date after the last gain change (target: 1 s).

    python benchmarks/bench_robustness_map.py [--changes 10] [--burst 5] [--grid -40:40:5]

A dashboard on paper-simulation with the live map on (the default coarse 5 x 5 grid, runs of
metrics.settle_s + 5 s), its live run playing in real time. Each trial changes controller.x.k0
through the editor, as a slider's callback does, and times from that call to the moment the map
of that preset is shown (the image handed to viser); a burst trial makes ``--burst`` changes 50 ms
apart and times from the last one. Prints the median and worst latency, the map's own compute
time, the maps computed / superseded, and the live run's speed (simulated s per wall s) while
it was all going. The worker's CPU seconds per map are what a map takes on an idle core. Quote
``uptime``'s load beside the figures: the machine is shared.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def main() -> int:
    import viser

    from app.gui.dashboard import Dashboard
    from handeye_core import presets

    ap = argparse.ArgumentParser()
    ap.add_argument("--changes", type=int, default=10)
    ap.add_argument("--burst", type=int, default=5)
    ap.add_argument("--grid", default="-40:40:5")
    a = ap.parse_args()
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    dash = Dashboard(server, presets.load_builtin("paper-simulation"), "paper-simulation",
                     tempfile.mkdtemp(), live_robustness=True, autoplay=True)
    r = dash.robustness
    r.yaw.value = r.pitch.value = a.grid
    dash.start()
    dash.runner.set_speed(1.0)

    def wait(rid: int, timeout: float = 120.0) -> float:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if r.map.shown_id >= rid and r.result is not None and r.result.id == rid:
                return r.result.shown_at
            time.sleep(0.002)
        raise SystemExit(f"map {rid} not shown within {timeout:g} s")

    wait(r.map.latest_id)  # the first map (the worker process starts and loads the kernel)
    latencies, computes, cpus, bursts = [], [], [], []
    t_sim0, t_wall0 = dash.runner.view().t, time.monotonic()
    k0 = 60.0
    for i in range(a.changes):
        k0 += 5.0
        t = time.monotonic()
        dash.editor.change({"controller.x.k0": k0})
        rid = r.map.latest_id
        latencies.append(wait(rid) - t)
        computes.append(r.result.compute_s)
        cpus.append(r.result.cpu_s)
        time.sleep(0.3)
    before = r.map.counts.done
    for i in range(a.burst):
        k0 += 5.0
        dash.editor.change({"controller.x.k0": k0})
        t = time.monotonic()
        time.sleep(0.05)
    rid = r.map.latest_id
    bursts.append(wait(rid) - t)
    burst_maps = r.map.counts.done - before
    view = dash.runner.view()
    speed = (view.t - t_sim0) / (time.monotonic() - t_wall0)
    print(f"map latency after one change: median {statistics.median(latencies):.2f} s, worst "
          f"{max(latencies):.2f} s over {len(latencies)} changes (compute median "
          f"{statistics.median(computes):.2f} s wall, {statistics.median(cpus):.2f} s of the "
          f"worker's CPU, i.e. on an idle core; debounce {r.map.debounce_s:g} s)")
    print(f"burst of {a.burst} changes 50 ms apart: map of the last one {bursts[0]:.2f} s after "
          f"it; maps finished during the burst {burst_maps} (superseded so far "
          f"{r.map.counts.superseded})")
    print(f"live run meanwhile: {speed:.2f} simulated s per wall s (real time = 1.00), state "
          f"{view.state}")
    print(f"load: {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f} {os.getloadavg()[2]:.2f}")
    dash.stop()
    server.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
