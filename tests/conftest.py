"""Shared helpers for the tests."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

# The dev tools (devtools/) are not installed with the package; the tests import them from the repo.
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from handeye_core import presets
from handeye_core.params import Preset


@pytest.fixture(scope="session", autouse=True)
def _user_data_folder(tmp_path_factory: pytest.TempPathFactory):
    """Point $XDG_DATA_HOME (the default user presets folder) at a temporary folder, for this
    process and the subprocesses it starts: tests never read or write the user's own presets."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("XDG_DATA_HOME", str(tmp_path_factory.mktemp("xdg-data")))
        yield


@pytest.fixture
def paper() -> Preset:
    """The built-in paper-simulation preset."""
    return presets.load_builtin("paper-simulation")


@pytest.fixture(scope="module")
def server():
    """A real viser server (port 0) shared by a test module; no browser is connected."""
    import viser

    s = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield s
    s.stop()


@pytest.fixture()
def dash(server, tmp_path):
    """A fresh dashboard on paper-simulation, not playing, with an empty presets folder."""
    from app.gui.dashboard import Dashboard

    server.gui.reset()
    server.scene.reset()
    d = Dashboard(server, presets.load_builtin("paper-simulation"), "paper-simulation", tmp_path,
                  autoplay=False)
    yield d
    d.stop()


@pytest.fixture()
def client(server):
    from helpers import RecordingClient

    return RecordingClient(server.gui)


@pytest.fixture(scope="module")
def browser():
    """Debian's headless Chromium (devtools/chromium.py), shared by a browser-test module."""
    from playwright.sync_api import sync_playwright

    from devtools.chromium import launch

    with sync_playwright() as p:
        b = launch(p)
        yield b
        b.close()


@pytest.fixture(scope="module")
def open_page(browser):
    """``open_page(port, width, height, **context)``: a page on a dashboard, its GUI up; every
    page opened is closed at the end of the module."""
    from devtools.chromium import open_dashboard

    pages = []

    def open_(port: int, width: int = 1500, height: int = 900, **context):
        pg = open_dashboard(browser, port, width, height, **context)
        pages.append(pg)
        return pg

    yield open_
    for pg in pages:
        if not pg.is_closed():
            pg.close()
