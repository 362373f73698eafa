"""How soon the dashboard's live Bode view is up to date after the last gain change, and what its
sweep costs.

    python benchmarks/bench_bode_view.py [--preset ladrc-circle] [--changes 10] [--pinned]

A dashboard on the preset with the live Bode view on (its short sweep: panels/bode.py's
LIVE_FREQS frequencies, LIVE_SETTLE_S, LIVE_PERIODS), the live robustness map and margins off
(their own benchmarks), its live run playing in real time. Each trial changes the controller's
gain (the LADRC's omega_c, the ADRC's k0) through the editor, as a slider's callback does, and
times from that call to the moment the curves of that preset are shown. ``--pinned`` pins the
run first, so each view also has the pinned reference's curve (measured once, then kept by the
worker). Prints the median and worst latency, the worker's compute time and CPU seconds, and the
live run's speed meanwhile. Quote ``uptime``'s load beside the figures: the machine is shared.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

from live_view import print_speed, start_dashboard, time_changes, wait_shown


def main() -> int:
    from handeye_core import presets

    ap = argparse.ArgumentParser()
    ap.add_argument("--preset", default="ladrc-circle")
    ap.add_argument("--changes", type=int, default=10)
    ap.add_argument("--pinned", action="store_true")
    a = ap.parse_args()
    preset = presets.load_builtin(a.preset)
    ladrc = preset.controller.kind == "ladrc"
    key = "controller.ladrc.x.omega_c" if ladrc else "controller.x.k0"
    server, dash = start_dashboard(preset, a.preset, live_bode=True)
    b = dash.bode
    # the first view (the worker process starts and loads the kernel)
    wait_shown(b, b.request(), "Bode view", 300.0)
    if a.pinned:
        dash.runner.pin()
        while dash.runner.pinned is None:
            time.sleep(0.01)
        wait_shown(b, b.request(), "Bode view", 300.0)
    value = float(preset.controller.ladrc.x.omega_c if ladrc else preset.controller.x.k0)
    trials = time_changes(dash, b, key, value, a.changes, "Bode view", 300.0)
    latencies, computes, cpus = trials.latencies, trials.computes, trials.cpus
    req = b.bode_request()
    pinned = ", the pinned curve beside it" if a.pinned else ""
    print(f"{a.preset}: Bode view shown after one change: median "
          f"{statistics.median(latencies):.2f} s, worst {max(latencies):.2f} s over "
          f"{len(latencies)} changes (sweep median {statistics.median(computes):.2f} s wall, "
          f"{statistics.median(cpus):.2f} s of the worker's CPU; {len(req.freqs_hz)} frequencies "
          f"{req.freqs_hz[0]:.3g} to {req.freqs_hz[-1]:.3g} Hz, settle {req.settle_s:g} s, "
          f"{req.periods} periods{pinned}; debounce {b.live.debounce_s:g} s)")
    print_speed(trials)
    print(f"load: {os.getloadavg()[0]:.1f} (1 min) on {os.cpu_count()} cores")
    dash.stop()
    server.stop()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
