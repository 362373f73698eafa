"""A finished run sends nothing to a connected tab until something changes (app/gui/dashboard.py)."""

from __future__ import annotations

import tempfile
import threading
import time
from pathlib import Path

import pytest
import viser
from websockets.sync.client import connect

from app.gui.dashboard import Dashboard
from app.runtime.origin import start_server
from handeye_core.presets import load_builtin
from helpers import wait_for


@pytest.fixture()
def tab():
    """A dashboard on a 1 s run and one websocket client, as a tab, counting received bytes."""
    server = start_server("127.0.0.1", 0, verbose=False)
    preset = load_builtin("paper-simulation", {"scenario.duration_s": 1.0})
    dash = Dashboard(server, preset, "paper-simulation", Path(tempfile.mkdtemp()), autoplay=False)
    dash.start()
    port = server.get_port()
    received: list[tuple[float, int]] = []
    stop = threading.Event()

    def listen() -> None:
        try:
            with connect(f"ws://127.0.0.1:{port}/", origin=f"http://127.0.0.1:{port}",
                         subprotocols=[f"viser-v{viser.__version__}"], max_size=None,
                         ping_interval=None) as ws:
                while not stop.is_set():
                    try:
                        received.append((time.monotonic(), len(ws.recv(timeout=0.1))))
                    except TimeoutError:
                        pass
        except Exception as exc:  # noqa: BLE001  # reported by the test, not lost in a thread
            errors.append(exc)

    errors: list[Exception] = []
    thread = threading.Thread(target=listen, daemon=True)
    thread.start()
    dash.listening = lambda: thread.is_alive() and not errors  # type: ignore[attr-defined]
    yield dash, received
    stop.set()
    thread.join(2.0)
    dash.stop()
    server.stop()


def _bytes_between(received: list[tuple[float, int]], a: float, b: float) -> int:
    return sum(n for t, n in received if a <= t < b)


def test_a_finished_run_sends_nothing_until_something_changes(tab) -> None:
    dash, received = tab
    wait_for(lambda: received, timeout_s=20)  # the tab got the initial state
    dash.runner.set_speed(5.0)
    dash.runner.play()
    wait_for(lambda: dash.runner.view().status == "finished", timeout_s=30)
    time.sleep(0.6)  # the last frame, its charts and the "Run finished" notification
    t0 = time.monotonic()
    renders = dash.render_count
    time.sleep(1.5)
    t1 = time.monotonic()
    assert dash.listening(), "the tab's connection ended"
    assert _bytes_between(received, t0, t1) == 0
    assert dash.render_count == renders
    dash.runner.reset()  # a change: the dashboard pushes it
    wait_for(lambda: dash.render_count > renders, timeout_s=10, what="a push after the reset")
    dash.runner.play()  # and the tab receives the new run
    wait_for(lambda: _bytes_between(received, t1, time.monotonic()) > 0, timeout_s=20,
             what="bytes after the reset")
    assert dash.listening()
