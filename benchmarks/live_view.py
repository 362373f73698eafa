"""What the live-view benchmarks share (bench_margins.py, bench_bode_view.py): a dashboard with one
live view on, its live run playing in real time, and the time from a gain change made through the
editor (as a slider's callback makes it) to the moment that view shows the changed preset.

A view here is a panel with ``request()``, ``result`` (``id``, ``shown_at``, ``compute_s``,
``cpu_s``) and ``live`` (a LiveMap: ``shown_id``, ``latest_id``), as the Margins and Bode panels
are.
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from dataclasses import dataclass
from typing import Any

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def start_dashboard(preset: Any, name: str, **views: bool) -> tuple[Any, Any]:
    """(server, dashboard) on ``preset`` with ``views`` on (live_margins=True, ...), started,
    playing at real time."""
    import viser

    from app.gui.dashboard import Dashboard

    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    dash = Dashboard(server, preset, name, tempfile.mkdtemp(), autoplay=True, **views)
    dash.start()
    dash.runner.set_speed(1.0)
    return server, dash


def wait_shown(view: Any, rid: int, what: str, timeout_s: float) -> float:
    """The time.monotonic() at which ``view`` showed request ``rid`` (exits when it does not in
    ``timeout_s``)."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if view.result is not None and view.result.id == rid and view.live.shown_id >= rid:
            return view.result.shown_at
        time.sleep(0.002)
    raise SystemExit(f"{what} {rid} not shown within {timeout_s:g} s")


@dataclass
class Trials:
    """Each change's latency (s, change to shown), the worker's compute wall and CPU seconds, and
    the live run's speed meanwhile (simulated s per wall s)."""

    latencies: list[float]
    computes: list[float]
    cpus: list[float]
    speed: float


def time_changes(dash: Any, view: Any, key: str, value: float, changes: int, what: str,
                 timeout_s: float) -> Trials:
    """Change ``key`` by 2 % ``changes`` times through the editor, 0.3 s apart, each timed until
    ``view`` shows it."""
    latencies, computes, cpus = [], [], []
    t_sim0, t_wall0 = dash.runner.view().t, time.monotonic()
    for _ in range(changes):
        value *= 1.02
        t = time.monotonic()
        dash.editor.change({key: value})
        latencies.append(wait_shown(view, view.live.latest_id, what, timeout_s) - t)
        computes.append(view.result.compute_s)
        cpus.append(view.result.cpu_s)
        time.sleep(0.3)
    speed = (dash.runner.view().t - t_sim0) / (time.monotonic() - t_wall0)
    return Trials(latencies, computes, cpus, speed)


def print_speed(trials: Trials) -> None:
    print(f"live run meanwhile: {trials.speed:.2f} simulated s per wall s (real time = 1.00)")
