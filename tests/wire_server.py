"""The dashboard served on 127.0.0.1 in a process of its own, for tests that load its wire (a test
helper: the test measures this process's RSS from /proc, so the server is all it holds).

Prints ``PORT <port> UPLOAD <preset upload button uuid> SESSION <session upload button uuid>``
once the simulation is compiled and playing, then answers each stdin line ``t`` with
``T <simulated seconds> <frames stepped>``; stdin closed stops it. The run lasts an hour of
simulated time, so it never ends during a test.
"""

from __future__ import annotations

import sys
import tempfile
import threading
from pathlib import Path


def main() -> None:
    from handeye_core import presets as store

    from app.gui.dashboard import Dashboard
    from app.server.origin import start_server

    preset = store.load_builtin(store.DEFAULT_PRESET, {"scenario.duration_s": 3600.0})
    server = start_server("127.0.0.1", 0, verbose=False)
    folder = Path(tempfile.mkdtemp(prefix="wire-presets-"))
    dashboard = Dashboard(server, preset, store.DEFAULT_PRESET, folder, autoplay=True)
    runner = dashboard.runner
    stepped = [0]
    tick = runner.tick

    def counted(wall_s: float) -> int:  # frames stepped, counted outside the runner's own pace
        n = tick(wall_s)
        stepped[0] += n
        return n

    runner.tick = counted  # type: ignore[method-assign]
    ready = threading.Event()
    dashboard.start()
    dashboard.preparation.when_ready(ready.set)
    ready.wait(600)
    print(f"PORT {server.get_port()} UPLOAD {dashboard.presets.upload_button._impl.uuid} "
          f"SESSION {dashboard.session.upload_button._impl.uuid}", flush=True)
    for line in sys.stdin:
        if line.strip() == "t":
            print(f"T {runner.live.sim.t!r} {stepped[0]}", flush=True)
    dashboard.stop()
    server.stop()


if __name__ == "__main__":
    main()
