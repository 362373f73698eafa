"""Helpers of the tests: presets with a few values changed, a stand-in browser tab, button presses."""

from __future__ import annotations

import functools
import os
import threading
import time
from collections.abc import Callable
from contextlib import contextmanager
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


def load_stretch() -> float:
    """How many times slower than quiet this machine runs now: the 1-minute load average per core,
    at least 1. A wall-time bound that is a requirement on a quiet machine (Ctrl-C ends a sweep
    within 2 s) is allowed this many times its value, so it holds under load and is the
    requirement itself on a quiet machine; what the program controls (the CPU time it spends) is
    checked against the bound unstretched."""
    return max(1.0, os.getloadavg()[0] / (os.cpu_count() or 1))


def cpu_s(pid: int) -> float:
    """CPU time (user + system, all threads) that process pid has used so far, s (Linux /proc)."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rpartition(")")[2].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def preset_with(base: Preset | None = None, **sections: dict[str, Any]) -> Preset:
    """A validated copy of ``base`` (default: the paper simulation) with sections updated."""
    data = presets.to_dict(base or Preset())
    for name, values in sections.items():
        node = data
        for part in name.split("__"):
            node = node[part]
        node.update(values)
    return Preset.model_validate(data)


# -- real-browser tests (Playwright pages of the dashboard) ---------------------------------------
def browser_marks() -> list:
    """The marks of a real-browser test module: skipped, saying why, without playwright or
    Debian's Chromium."""
    import importlib.util

    import pytest

    from devtools.chromium import CHROMIUM

    return [pytest.mark.browser,
            pytest.mark.skipif(importlib.util.find_spec("playwright") is None,
                               reason="playwright (python) is not installed"),
            pytest.mark.skipif(not CHROMIUM.exists(),
                               reason=f"{CHROMIUM} is missing (apt-get install chromium)")]


def by_id(page: Any, handle: Any) -> Any:
    """The element viser gave ``handle``'s id (a number box, a slider)."""
    return page.locator(f'[id="{handle._impl.uuid}"]')


def row_input(page: Any, handle: Any) -> Any:
    """The input(s) of a control's row (text inputs carry no id of their own)."""
    label = page.locator(f'label[for="{handle._impl.uuid}"]')
    return label.locator("xpath=ancestor::div[contains(@class, 'mantine-Flex-root')][1]//input")


def mouse_click(locator: Any) -> None:
    """A real mouse click at the element's centre.

    On 2 loaded cores software WebGL can starve the page's animation frames, and Playwright's
    locator.click waits for one (scrolling into view) until it times out; viser's tabs listen to
    pointer events, so a DOM click() would not do. The mouse events need no frame.
    """
    locator.wait_for(state="attached")
    locator.evaluate("e => e.scrollIntoView({block: 'center'})")  # typing may have scrolled away
    box = None
    for _ in range(50):
        box = locator.bounding_box()
        if box is not None and box["width"] > 0:
            break
        time.sleep(0.1)
    assert box is not None, "element not laid out"
    locator.page.mouse.click(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)


def click_until(locator: Any, done: Callable[[], bool], what: str, timeout_s: float = 60.0) -> None:
    """Click ``locator`` (a real mouse click) until ``done()`` holds, waiting 5 s after each
    click: on a loaded machine a click can land while the page is still laying the button out,
    and does nothing. For actions that may safely be repeated (pin, restart, unpin)."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        mouse_click(locator)
        settle_by = min(end, time.monotonic() + 5.0)
        while time.monotonic() < settle_by:
            if done():
                return
            time.sleep(0.05)
    raise AssertionError(f"timed out clicking for {what}")


def choose(page: Any, label: str, option: str, timeout_s: float = 60.0) -> None:
    """Pick ``option`` in the dropdown labelled ``label`` as a user does (open it, click the
    option) until the box shows it: on a busy page a click that lands while a folder is still
    opening, or before the page has laid the box out, opens nothing."""
    from playwright.sync_api import TimeoutError as PlaywrightTimeout

    box = page.get_by_label(label, exact=True)
    item = page.get_by_role("option", name=option, exact=True)
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if box.get_attribute("aria-expanded") != "true":
            mouse_click(box)
        try:
            item.wait_for(state="visible", timeout=5_000)
            mouse_click(item)
        except PlaywrightTimeout:
            continue
        shown = time.monotonic() + 5.0
        while time.monotonic() < shown:
            if box.input_value() == option:
                return
            time.sleep(0.05)
    raise AssertionError(f"{label!r} does not show {option!r} after {timeout_s:g} s "
                         f"(it shows {box.input_value()!r})")


def show_gains(page: Any, axis: str = "X axis", block: str = "NLSEF") -> None:
    """Open the Gains tab, then ``axis``'s tab and its ADRC block's tab (k0 is in NLSEF), each
    clicked until it is the selected tab (a click landing while the page reflows, after a resize
    on a loaded machine, selected nothing and the next tab was never shown)."""
    for name in ("Gains", axis, block):
        tab = page.get_by_role("tab", name=name, exact=True)
        click_until(tab, lambda t=tab: t.get_attribute("aria-selected") == "true",
                    what=f"the {name} tab to open")


WATCH_JS = """([id]) => {  // log [Date.now(), value] at every change of the box's value
  if (window.__watch) clearInterval(window.__watch.timer);
  const w = window.__watch = {log: [], last: undefined};
  w.timer = setInterval(() => {
    const box = document.getElementById(id);
    const v = box ? box.value : null;
    if (v !== w.last) { w.last = v; w.log.push([Date.now(), v]); }
  }, 5);
}"""


def take_log(pg) -> list[tuple[float, str]]:
    """The [browser ms, value] changes ``pg``'s watched box logged since the last call."""
    return [tuple(e) for e in pg.evaluate(
        "() => { const l = window.__watch.log; window.__watch.log = []; return l; }")]


@contextmanager
def served_dashboard(folder, preset: str | Preset = "paper-simulation", render_hz: float = 10.0,
                     *, name: str | None = None,
                     before_start: Callable[[Any], None] | None = None, **options: Any):
    """A started Dashboard on a real server (port 0, the page passes the Origin check), presets
    folder ``folder``: ``(dashboard, server)``, stopped on exit. ``preset`` is a built-in's name
    or a preset (then called ``name``); ``options`` go to Dashboard (autoplay, live_bode, ...);
    ``before_start(dashboard)`` runs before its threads start (controls set without a request)."""
    from app.gui.dashboard import Dashboard
    from app.server.origin import start_server

    if isinstance(preset, str):
        name, preset = name or preset, presets.load_builtin(preset)
    server = start_server("127.0.0.1", 0, verbose=False)
    try:
        dash = Dashboard(server, preset, name or "preset", folder, render_hz=render_hz,
                         **options)
        if before_start is not None:
            before_start(dash)
        dash.start()
    except BaseException:
        server.stop()
        raise
    try:
        yield dash, server
    finally:
        dash.stop()
        server.stop()


#: Noisy recorded runs the step API and the C export are checked against: the paper's gains, the
#: experiment's gains (different on X and Y), the LADRC, and 20 substeps with a one-frame delay.
RECORDED_RUNS = ("paper-simulation", "experiment-gains-circle", "ladrc-circle", "square-arm")


def recorded_run(name: str, overrides: dict[str, Any] | None = None) -> tuple[Preset, Any]:
    """A built-in preset and the rows of its simulated run (cached per process): per frame, what
    the law was given (pm_x, pm_y after the delay line; p_ref_x, p_ref_y) and what it commanded."""
    return _recorded_run(name, tuple(sorted((overrides or {}).items())))


@functools.cache
def _recorded_run(name: str, overrides: tuple[tuple[str, Any], ...]) -> tuple[Preset, Any]:
    from handeye_core.sim import Simulation

    preset = presets.load_builtin(name, overrides=dict(overrides))
    rows = Simulation(preset).run().trace.data
    rows.setflags(write=False)
    return preset, rows


def ctrl_c_in_the_rig_page(monkeypatch) -> threading.Event:
    """An event that, once set, makes the rig's page raise KeyboardInterrupt at its next redraw:
    Ctrl-C where serve_rig handles it, at a known point (a signal raised by another thread lands
    wherever the main thread happens to be, and on a cold cache that may be outside the page's
    loop)."""
    from app.rig import page as rig_page

    now = threading.Event()

    class CtrlC(rig_page.RigPage):
        def update(self) -> None:
            if now.is_set():
                raise KeyboardInterrupt
            super().update()

    monkeypatch.setattr(rig_page, "RigPage", CtrlC)
    return now


def rig_processes_seen(monkeypatch) -> list:
    """The RigProcess objects the rig command makes, in order (its loop's process, as started),
    with the page redrawn every 50 ms so a test does not wait on its pace."""
    from app.rig import serve
    from app.rig.proc import RigProcess

    seen: list[RigProcess] = []

    class Seen(RigProcess):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            seen.append(self)

    monkeypatch.setattr(serve, "RigProcess", Seen)
    monkeypatch.setattr(serve, "REDRAW_S", 0.05)
    return seen
