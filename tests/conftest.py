"""Shared helpers for the tests."""

from __future__ import annotations

from typing import Any

import pytest

from handeye_core import presets
from handeye_core.params import Preset


def preset_with(base: Preset | None = None, **sections: dict[str, Any]) -> Preset:
    """A validated copy of ``base`` (default: the paper simulation) with sections updated."""
    data = presets.to_dict(base or Preset())
    for name, values in sections.items():
        node = data
        for part in name.split("__"):
            node = node[part]
        node.update(values)
    return Preset.model_validate(data)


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
    from app.dashboard import Dashboard

    server.gui.reset()
    server.scene.reset()
    d = Dashboard(server, presets.load_builtin("paper-simulation"), "paper-simulation", tmp_path,
                  autoplay=False)
    yield d
    d.stop()


@pytest.fixture()
def client(server):
    from gui_helpers import RecordingClient

    return RecordingClient(server.gui)
