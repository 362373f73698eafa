"""A finished run sends nothing to a connected tab until something changes (app/gui/dashboard.py)."""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import pytest

from app.gui.dashboard import Dashboard
from app.server.origin import start_server
from devtools.ws_tab import WebsocketTab
from handeye_core.presets import load_builtin
from helpers import wait_for


@pytest.fixture()
def tab():
    """A dashboard on a 1 s run and one websocket client, as a tab, counting received bytes."""
    server = start_server("127.0.0.1", 0, verbose=False)
    preset = load_builtin("paper-simulation", {"scenario.duration_s": 1.0})
    dash = Dashboard(server, preset, "paper-simulation", Path(tempfile.mkdtemp()), autoplay=False)
    dash.start()
    with WebsocketTab(server.get_port()) as ws:
        yield dash, ws
    dash.stop()
    server.stop()


def test_a_finished_run_sends_nothing_until_something_changes(tab) -> None:
    dash, ws = tab
    wait_for(lambda: ws.received, timeout_s=20)  # the tab got the initial state
    dash.runner.set_speed(5.0)
    dash.runner.play()
    wait_for(lambda: dash.runner.view().status == "finished", timeout_s=30)
    time.sleep(0.6)  # the last frame, its charts and the "Run finished" notification
    t0 = time.monotonic()
    renders = dash.render_count
    time.sleep(1.5)
    t1 = time.monotonic()
    assert ws.alive, f"the tab's connection ended: {ws.errors}"
    assert ws.bytes_between(t0, t1) == 0
    assert dash.render_count == renders
    dash.runner.reset()  # a change: the dashboard pushes it
    wait_for(lambda: dash.render_count > renders, timeout_s=10, what="a push after the reset")
    dash.runner.play()  # and the tab receives the new run
    wait_for(lambda: ws.bytes_between(t1, time.monotonic()) > 0, timeout_s=20,
             what="bytes after the reset")
    assert ws.alive
