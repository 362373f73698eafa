"""Websocket traffic to one connected tab while a run plays, and after it has finished.

A finished (or paused) run should send nothing until something changes. This starts a dashboard
on a short run (scenario.duration_s = --run-s, played at x1), connects one websocket client with
the page's own Origin (as viser's client does), and counts the bytes it receives per second
while the run plays and then over --seconds after the run has finished.

Usage: python benchmarks/bench_idle_traffic.py [--run-s 3] [--seconds 5]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from app.gui.dashboard import Dashboard  # noqa: E402
from app.server.origin import start_server  # noqa: E402
from devtools.ws_tab import WebsocketTab  # noqa: E402
from handeye_core.presets import load_builtin  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run-s", type=float, default=3.0, help="simulated length of the run")
    ap.add_argument("--seconds", type=float, default=5.0, help="measuring time after it ends")
    args = ap.parse_args()

    server = start_server("127.0.0.1", 0, verbose=False)
    preset = load_builtin("paper-simulation", {"scenario.duration_s": args.run_s})
    dash = Dashboard(server, preset, "paper-simulation", Path(tempfile.mkdtemp()), autoplay=False)
    dash.start()
    tab = WebsocketTab(server.get_port()).start()
    time.sleep(2.0)  # the initial state
    dash.runner.play()
    t_play = time.monotonic()
    while dash.runner.view().status == "running":
        time.sleep(0.05)
    t_end = time.monotonic()
    time.sleep(0.5)  # the last frame and the "Run finished" notification
    t0 = time.monotonic()
    time.sleep(args.seconds)
    t1 = time.monotonic()
    tab.stop()
    dash.stop()
    server.stop()
    if tab.errors:
        raise SystemExit(f"the tab's connection failed: {tab.errors[0]}")

    def rate(a: float, b: float) -> float:
        return tab.bytes_between(a, b) / max(b - a, 1e-9)

    print(f"playing (x1, {t_end - t_play:.1f} s): {rate(t_play, t_end) / 1e6:.3f} MB/s")
    print(f"finished ({args.seconds:g} s, from 0.5 s after the end): "
          f"{rate(t0, t1) / 1e6:.4f} MB/s, {tab.messages_between(t0, t1)} messages")


if __name__ == "__main__":
    main()
