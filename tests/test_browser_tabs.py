"""Two tabs that agree once and keep agreeing, in a real browser under load.

Two tabs type different values of one gain at (almost) the same moment, 10 times (each order of
the two tabs at each of 0 to 100 ms apart once). Each page logs every change of its box (a watcher
in the page, on the machine's clock). Each round must end with both tabs showing the value the
simulation uses, each tab having changed to it at most once after its own typing (no detour
through the other tab's value: the double switch), and both must still show it HOLD_S later (no
late flip: a late echo would come within the controls' SETTLE_S, 0.3 s). The root cause of the
double switch and the fix are described in docs/architecture-threads.md.

One CPU-bound process (started here, ended here by its id) keeps a core busy all along.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time

import pytest
from viser._messages import GuiUpdateMessage  # what a tab's edit arrives as (viser 1.1.1)

from app.gui.widgets.controls import SETTLE_S
from helpers import WATCH_JS, browser_marks, served_dashboard, show_gains, take_log, wait_for

pytestmark = browser_marks()

ROUNDS = 10  # every pair of (which tab types first, 0-100 ms apart) once: i % 2 and i % 5
HOLD_S = 1.0  # both tabs must still show the value in use this long after agreeing

_TYPE_JS = """([id, value, atMs]) => {  // type value into the box at browser time atMs
  setTimeout(() => {
    const box = document.getElementById(id);
    const set = Object.getOwnPropertyDescriptor(HTMLInputElement.prototype, "value").set;
    box.focus();
    set.call(box, value);
    box.dispatchEvent(new Event("input", {bubbles: true}));
  }, Math.max(0, atMs - Date.now()));
}"""

def _values(pg) -> list[float]:
    """The values ``pg``'s box changed to since the last call, in order."""
    return [float(v) for _, v in take_log(pg) if v not in (None, "")]


def _shown(pg, uuid: str) -> float:
    return float(pg.locator(f'[id="{uuid}"]').input_value())


@pytest.fixture(scope="module")
def busy_core():
    """A CPU-bound process beside the test (the load), ended by its own id."""
    # It watches its parent and ends when the test run does, even a killed one.
    spin = f"import os\nwhile os.getppid() == {os.getpid()}:\n    pass"
    proc = subprocess.Popen([sys.executable, "-c", spin])
    yield proc
    proc.kill()
    proc.wait()


@pytest.fixture(scope="module")
def app(tmp_path_factory):
    with served_dashboard(tmp_path_factory.mktemp("presets")) as started:
        yield started


def test_two_tabs_editing_at_once_change_to_the_value_in_use_once_and_keep_it(
        app, open_page, busy_core) -> None:
    dash, server = app
    pages = [open_page(server.get_port(), 1280, 800), open_page(server.get_port(), 1280, 800)]
    handle = dash.gains.controls["controller.x.r"].handles[0]
    uuid = handle._impl.uuid
    for pg in pages:
        # The 3D view is hidden first: without a GPU each software-WebGL frame holds a page for
        # ~0.3 s (two pages drawing beside the busy core stalled a click for over 30 s), and the
        # edits must really be typed at the same moment. The server is loaded all the same: the
        # run plays, and both pages keep receiving every scene and chart update.
        pg.add_style_tag(content="canvas { display: none !important; }")
    for pg in pages:
        show_gains(pg, "X axis", "TD")  # r is in the TD block
        pg.evaluate(WATCH_JS, [uuid])
    applied: list[tuple[float, float]] = []  # (monotonic s, r) of every edit reaching the server

    def arrival(_client_id, message) -> None:  # runs beside viser's own handler of the edit
        if message.uuid == uuid and "value" in message.updates:
            applied.append((time.monotonic(), float(message.updates["value"])))

    server.gui._websock_interface.register_handler(GuiUpdateMessage, arrival)
    dash.runner.play()
    wait_for(lambda: all(_shown(pg, uuid) == dash.editor.preset.controller.x.r for pg in pages),
             what="both tabs to show r")
    # Each watcher polls on the page's own timer: wait until both have logged the value shown
    # now, so that it is not counted as a change of round 0.
    start_r = dash.editor.preset.controller.x.r
    primed: list[list[float]] = [[], []]

    def watching() -> bool:
        for seen, pg in zip(primed, pages):
            seen.extend(_values(pg))
        return all(start_r in seen for seen in primed)

    wait_for(watching, what="both pages' watchers to log r")
    doubles, flips, late = [], [], 0
    for i in range(ROUNDS):
        values = (20.0 + i, 70.0 + i)  # new values every round
        first = i % 2  # which tab types first
        at = pages[0].evaluate("Date.now()") + 300.0
        apart = 25.0 * (i % 5)  # 0 to 100 ms apart: edits that cross on their way
        start = len(applied)
        for k, pg in enumerate(pages):
            pg.evaluate(_TYPE_JS, [uuid, f"{values[k]:g}", at + (apart if k != first else 0.0)])

        def arrived() -> dict[float, float]:
            """When each typed value reached the server this round (monotonic s)."""
            return {v: t for t, v in applied[start:] if v in values}

        wait_for(lambda: len(arrived()) == 2, timeout_s=20.0, what=f"both edits (round {i})")
        used = max(values, key=lambda v: arrived()[v])  # the later edit wins at the server

        def agree() -> bool:
            return (dash.runner.sim.preset.controller.x.r == used
                    and all(_shown(pg, uuid) == used for pg in pages))

        wait_for(agree, timeout_s=20.0, what=f"both tabs to show the value in use (round {i})")
        end = time.monotonic() + HOLD_S
        while time.monotonic() < end:  # watched all along, not only at the end
            if not all(_shown(pg, uuid) == used for pg in pages):
                flips.append((i, used, [_shown(pg, uuid) for pg in pages]))
                break
            time.sleep(0.1)
        # Edits the server got more than SETTLE_S apart did not cross there: the first was
        # confirmed to every tab before the second came. A tab stalled under load may then type
        # after it got that confirmation and show it first, or type before it but have its edit
        # reach the server only after it (it then shows its own, the first, its own). Those
        # rounds may show the first value around the tab's own; crossing edits may not.
        t = arrived()
        crossed = abs(t[values[0]] - t[values[1]]) < SETTLE_S
        late += not crossed
        earlier = min(values, key=lambda v: t[v])
        for k, pg in enumerate(pages):
            seen = _values(pg)
            want = [values[k]] + ([used] if used != values[k] else [])
            stalled = ([earlier] + want, [values[k], earlier, values[k]])
            if seen != want and (crossed or seen not in stalled):
                doubles.append((i, k, values[k], used, seen, "crossed" if crossed else "apart"))
        assert dash.editor.preset.controller.x.r == used == dash.runner.sim.preset.controller.x.r
    print(f"{ROUNDS} rounds ({late} with edits reaching the server more than SETTLE_S apart): "
          f"{len(doubles)} tab(s) changed more than once, {len(flips)} flip(s) within "
          f"{HOLD_S:g} s")
    assert late <= ROUNDS // 2, "the pages were too stalled to type at the same moment"
    assert flips == [], f"(round, value in use, shown): {flips}"
    assert doubles == [], (f"(round, tab, typed, in use, the values it showed, crossed or apart "
                           f"at the server): {doubles}")
