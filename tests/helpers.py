"""Helpers of the tests: presets with a few values changed, a stand-in browser tab, button presses."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import viser

from handeye_core import presets
from handeye_core.params import Preset


class RecordingClient:
    """Stands in for a browser tab: records notifications and downloads; modals go to a GUI."""

    def __init__(self, gui: viser.GuiApi):
        self.gui = gui
        self.notes: list[tuple[str, str]] = []
        self.downloads: list[tuple[str, bytes]] = []

    def add_notification(self, title: str, body: str, **_: Any) -> None:
        self.notes.append((title, body))

    def send_file_download(self, name: str, content: bytes, **_: Any) -> None:
        self.downloads.append((name, content))


class FakeEvent:
    def __init__(self, client: Any, target: Any = None):
        self.client, self.target = client, target


def press(button: Any, client: Any) -> None:
    """Run a button's click callbacks as if a tab clicked it."""
    for cb in list(button._impl.update_cb):
        cb(FakeEvent(client, button))


def wait_for(predicate: Callable[[], bool], timeout_s: float = 30.0, what: str = "it") -> None:
    """Poll until ``predicate`` holds (a correctness wait, not a speed assertion)."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if predicate():
            return
        time.sleep(0.02)
    raise AssertionError(f"timed out waiting for {what}")


def preset_with(base: Preset | None = None, **sections: dict[str, Any]) -> Preset:
    """A validated copy of ``base`` (default: the paper simulation) with sections updated."""
    data = presets.to_dict(base or Preset())
    for name, values in sections.items():
        node = data
        for part in name.split("__"):
            node = node[part]
        node.update(values)
    return Preset.model_validate(data)
