"""How soon the live Margins are up to date after the last gain change (target: 1 s), and what a
margin search costs on the command line.

    python benchmarks/bench_margins.py [--preset paper-simulation] [--changes 10] [--cli]

A dashboard on the preset with the live margins on (the default search: 4 candidates a round,
8 azimuths of the pose cone, runs of metrics.settle_s + 5 s), the live robustness map off (its
own benchmark is bench_robustness_map.py), its live run playing in real time. Each trial changes
controller.x.k0 (the LADRC's omega_c) through the editor, as a slider's callback does, and times
from that call to the moment the margins of that preset are shown. Prints the median and worst
latency, the search's own compute time and the worker's CPU seconds (what a search takes on an
idle core), its runs and rounds, and the live run's speed meanwhile. ``--cli`` also times the
command's search at the preset's own run length, in-process. Quote ``uptime``'s load beside the
figures: the machine is shared.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys

from live_view import print_speed, start_dashboard, time_changes, wait_shown


def main() -> int:
    from handeye_core import presets

    ap = argparse.ArgumentParser()
    ap.add_argument("--preset", default="paper-simulation")
    ap.add_argument("--changes", type=int, default=10)
    ap.add_argument("--cli", action="store_true")
    a = ap.parse_args()
    preset = presets.load_builtin(a.preset)
    key = "controller.x.k0" if preset.controller.kind == "adrc" else \
        "controller.ladrc.x.omega_c"
    server, dash = start_dashboard(preset, a.preset, live_margins=True)
    m = dash.margins
    # the first search (the worker process starts and loads the kernel)
    wait_shown(m, m.request(), "margins", 120.0)
    value = float(preset.controller.x.k0 if key == "controller.x.k0"
                  else preset.controller.ladrc.x.omega_c)
    trials = time_changes(dash, m, key, value, a.changes, "margins", 120.0)
    latencies, computes, cpus = trials.latencies, trials.computes, trials.cpus
    r = m.result.margins
    print(f"{a.preset}: margins shown after one change: median {statistics.median(latencies):.2f} "
          f"s, worst {max(latencies):.2f} s over {len(latencies)} changes (search median "
          f"{statistics.median(computes):.2f} s wall, {statistics.median(cpus):.2f} s of the "
          f"worker's CPU; {r['runs']} runs in {r['rounds']} rounds of "
          f"{m.result.length_s:g} s; debounce {m.live.debounce_s:g} s)")
    print_speed(trials)
    dash.stop()
    server.stop()
    if a.cli:
        import time

        from handeye_core.margins import search

        t = time.perf_counter()
        got = search(preset)
        print(f"command line, {preset.scenario.duration_s:g} s runs: {got.runs} runs in "
              f"{got.rounds} rounds, {time.perf_counter() - t:.2f} s")
    print(f"load: {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f} {os.getloadavg()[2]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
