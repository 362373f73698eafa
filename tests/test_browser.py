"""Real-browser tests: Playwright driving Debian's Chromium against one shared dashboard server.

Skipped, with the reason shown, when playwright or /usr/bin/chromium is missing (.ci/run installs
chromium). One server, one browser and one page are shared by the module to keep this fast.
"""

from __future__ import annotations


import math
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from app.gui.panels.gains import GROUPS
from handeye_core import presets as store
from helpers import (WATCH_JS, browser_marks, by_id, choose, click_until, load_stretch,
                     mouse_click, row_input, show_gains, take_log, wait_for)

try:
    from playwright.sync_api import Error as PlaywrightError
    from playwright.sync_api import expect
except ImportError:  # pragma: no cover - depends on the machine (skipped by browser_marks)
    expect = None
    PlaywrightError = Exception

pytestmark = browser_marks()


REPO = Path(__file__).resolve().parent.parent
FIRST_TAB_WAIT_S = 8.0  # server uptime before the first tab connects (see the first test)


@pytest.fixture(scope="module")
def app(tmp_path_factory: pytest.TempPathFactory):
    from app.gui.dashboard import Dashboard
    from app.server.origin import start_server
    from app.runtime.paths import default_presets_dir

    # The default user folder, as `handeye-dashboard` in a checkout uses it ($XDG_DATA_HOME points
    # at a temporary folder for the tests, see conftest.py).
    folder = default_presets_dir()
    folder.mkdir(parents=True, exist_ok=True)
    server = start_server("127.0.0.1", 0, verbose=False)  # the page passes the Origin check
    # 10 Hz pushes: software-rendered Chromium on 2 CI cores stays responsive to typing.
    dash = Dashboard(server, store.load_builtin("paper-simulation"), "paper-simulation", folder,
                     render_hz=10.0)
    dash.start()
    dash.started_at = time.monotonic()
    yield dash, server, folder
    dash.stop()
    server.stop()


@pytest.fixture(scope="module")
def page(app, open_page):
    _, server, _ = app
    return open_page(server.get_port(), 1500, 900)


def shown_t(page) -> float:
    """The simulated time the status line shows, s."""
    text = page.get_by_text(re.compile(r"t = [0-9.]+ s /")).first.inner_text()
    return float(re.search(r"t = ([0-9.]+) s", text).group(1))


def test_the_first_page_load_shows_the_run_from_its_start(app, request) -> None:
    """The run waits, paused at t = 0, until the first tab connects (no --autoplay).

    The server has been up for FIRST_TAB_WAIT_S when the tab connects; the rule does not depend on
    how long (nothing steps while paused: the runner tests check that), so a short wait keeps the
    suite fast. Two checks that hold however slowly the page loads: the session record shows the
    run stepped nothing before the connect, and the time the page shows when its GUI appears is
    at most the wall time since the connect (x1 speed), far below the server's uptime.
    """
    dash, _, _ = app
    time.sleep(max(0.0, FIRST_TAB_WAIT_S - (time.monotonic() - dash.started_at)))
    view = dash.runner.view()
    assert (view.t, view.state) == (0.0, "paused")
    page = request.getfixturevalue("page")
    shown = shown_t(page)  # read as soon as the GUI is up
    since_connect = time.monotonic() - dash.first_tab_at
    uptime = time.monotonic() - dash.started_at
    print(f"first view: t = {shown} s, {since_connect:.1f} s after the connect, "
          f"{uptime:.1f} s of uptime")
    # Nothing was stepped before the connect: the first change of the run is its Play, at step 0
    # (it does not wait for a cold kernel cache: the run steps interpreted until it is compiled).
    wait_for(lambda: dash.runner.session_snapshot().changes, 120, "the first tab's Play")
    first = dash.runner.session_snapshot().changes[0]
    assert (first.kind, first.step, first.t_s) == ("play", 0, 0.0)
    # The page shows the run from the connect on: at most the wall time since (x1, one frame of
    # margin), which is below the uptime by the wait before the connect.
    assert dash.runner.speed == 1.0
    assert shown <= since_connect + 0.1
    assert uptime - since_connect >= FIRST_TAB_WAIT_S - 0.1
    wait_for(lambda: dash.runner.view().state == "playing", what="the first tab to start the run")


def test_page_loads_and_the_3d_canvas_renders(app, page) -> None:
    dash, server, _ = app
    expect(page.locator("canvas").first).to_be_visible()
    wait_for(lambda: len(server.get_clients()) == 1, what="the tab to connect")
    client = next(iter(server.get_clients().values()))
    frame = client.get_render(height=240, width=320)
    assert frame.shape[:2] == (240, 320)
    rgb = np.asarray(frame)[..., :3].astype(float)
    # A rendered scene (grid, arm, frustum) is not one flat colour.
    assert rgb.std() > 5.0
    wait_for(lambda: dash.runner.view().t > 0.2, what="the simulation to run")


def test_a_gain_typed_in_the_browser_reaches_the_simulation_and_the_saved_preset(app, page) -> None:
    dash, _, folder = app
    show_gains(page)
    number = dash.gains.controls["controller.x.k0"].handles[0]
    box = by_id(page, number)
    # force: the panel re-renders while the run goes on; skip Playwright's "stable" wait.
    box.fill("123.5", force=True)
    box.press("Enter")
    wait_for(lambda: dash.runner.sim.preset.controller.x.k0 == 123.5, what="k0 in the sim")
    assert dash.runner.sim.preset.controller.y.k0 == 60.0
    expect(page.get_by_text("1 gain(s) differ", exact=False)).to_be_visible()
    page.get_by_role("tab", name="Presets").click()
    name = row_input(page, dash.presets.name)
    name.fill("browser-test", force=True)
    name.press("Enter")
    wait_for(lambda: dash.presets.name.value == "browser-test", what="the name to arrive")
    page.get_by_role("button", name="Save preset", exact=True).click()
    path = folder / "browser-test.toml"
    wait_for(path.exists, what="the saved file")
    assert store.load(path).controller.x.k0 == 123.5
    page.get_by_role("tab", name="Gains").click()


def test_a_broken_upload_shows_a_notification_and_changes_nothing(app, page, tmp_path) -> None:
    dash, _, _ = app
    before = dash.editor.preset
    page.get_by_role("tab", name="Presets").click()
    bad = store.builtin_text("paper-simulation").replace("j_hat = 0.9", "j_hat = 0.0", 1)
    upload = page.locator(f'[id="file_upload_{dash.presets.upload_button._impl.uuid}"]')
    upload.set_input_files(files=[{"name": "bad.toml", "mimeType": "application/toml",
                                   "buffer": bad.encode()}])
    note = page.locator(".mantine-Notification-root", has_text="controller.x.j_hat")
    expect(note).to_be_visible(timeout=15_000)
    expect(note).to_contain_text("bad.toml")
    # Only the refusal: viser's own "File uploaded successfully." toast is removed.
    page.wait_for_timeout(1000)
    expect(page.get_by_text("File uploaded successfully.")).to_have_count(0)
    assert dash.editor.preset == before
    assert dash.runner.sim.preset == before
    page.get_by_role("tab", name="Gains").click()


def test_choosing_a_comparison_preset_shows_its_metrics_column(app, page) -> None:
    dash, _, _ = app
    page.get_by_role("tab", name="Compare & tune").click()
    choose(page, "Compare with", "ibvs-circle (built-in)")
    wait_for(lambda: dash.runner.view().compared is not None, what="the compared run")
    assert dash.runner.view().compared.name == "ibvs-circle"
    expect(page.get_by_text("ibvs-circle (ibvs)", exact=False).first).to_be_visible()
    page.get_by_role("tab", name="Gains").click()


def uplot_series(page, title_part: str) -> dict[str, list[float | None]]:
    """The data the browser's chart (whose title contains ``title_part``) holds, by label."""
    return page.evaluate("""(part) => {
        const charts = Object.values(window.__viserTestpoints?.uplots || {}).map(x => x.chart);
        const c = charts.find(ch => (ch.root.querySelector('.u-title')?.textContent || '')
                                    .includes(part));
        if (!c) return null;
        const out = {};
        c.series.forEach((s, i) => { out[s.label] = Array.from(c.data[i]).map(
            v => Number.isFinite(v) ? v : null); });
        return out;
    }""", title_part)


def chart_has(page, title_part: str, predicate) -> bool:
    data = uplot_series(page, title_part)
    return data is not None and predicate(data)


def test_pin_and_restart_give_a_reference_equal_to_the_earlier_run(app, page) -> None:
    dash, _, _ = app
    page.get_by_role("button", name="Play", exact=True).click()  # the run may have ended
    wait_for(lambda: dash.runner.view().t > 1.5, what="some run to pin")
    click_until(page.get_by_role("button", name="Pin response", exact=True),
                lambda: dash.runner.view().reference is not None, "the pin")
    earlier = dash.runner.view().reference.history
    click_until(page.get_by_role("button", name="Apply and restart", exact=True),
                lambda: dash.runner.view().reference.rerun, "the restart")
    wait_for(lambda: (v := dash.runner.view()).reference.rerun and v.t > 1.5,
             what="the restarted run")
    ref = dash.runner.view().reference.history
    _, i, j = np.intersect1d(ref[:, 0], earlier[:, 0], return_indices=True)
    assert len(i) > 100 and np.array_equal(ref[i], earlier[j])  # exact: same seed, same frames
    # The browser draws it: same gains, so the dotted reference lies on the live line.
    wait_for(lambda: chart_has(page, "last 20 s (Fig. 3", lambda d: "pinned x" in d
                               and len(d["x [px]"]) > 50), what="the pinned series in the chart")
    d = uplot_series(page, "last 20 s (Fig. 3")
    both = [(a, b) for a, b in zip(d["x [px]"], d["pinned x"]) if a is not None and b is not None]
    assert len(both) > 50
    np.testing.assert_allclose([a for a, _ in both], [b for _, b in both], rtol=0, atol=1e-9)
    click_until(page.get_by_role("button", name="Unpin", exact=True),
                lambda: dash.runner.view().reference is None, "the unpin")


def test_a_live_change_is_marked_on_the_chart_with_its_key_and_value(app, page) -> None:
    dash, _, _ = app
    show_gains(page)
    page.get_by_role("button", name="Play", exact=True).click()
    wait_for(lambda: dash.runner.view().state == "playing", what="the run to play")
    box = by_id(page, dash.gains.controls["controller.x.k0"].handles[0])
    box.fill("77.5", force=True)
    box.press("Enter")
    wait_for(lambda: any(c.key == "controller.x.k0" and c.new == 77.5
                         for c in dash.runner.view().changes), what="the change to apply")
    change = next(c for c in dash.runner.view().changes if c.new == 77.5)

    def marked(d) -> bool:
        comb, k0, x = d.get("│ change"), d.get("x.k0"), d["t [s]"]
        if comb is None or k0 is None:
            return False
        up = [x[i] for i, v in enumerate(comb) if v is not None and v > 1.0]
        return any(abs(t - change.t_s) < 1e-9 for t in up) and k0[-1] == 77.5
    wait_for(lambda: chart_has(page, "last 20 s (Fig. 3", marked), what="the marker in the chart")
    # Hovering the chart shows the key and the value in effect in its legend.
    def hovered_legend() -> str:
        """The legend's text with the pointer near the chart's right end ("" if the chart was
        redrawn under the pointer: a pushed update can replace the element mid-hover)."""
        chart = page.locator(".uplot", has_text="last 20 s (Fig. 3").first
        try:
            chart.scroll_into_view_if_needed(timeout=5_000)
            over = chart.locator(".u-over").bounding_box(timeout=5_000)
            page.mouse.move(over["x"] + over["width"] - 3, over["y"] + over["height"] / 2)
            page.wait_for_timeout(200)
            return chart.locator(".u-legend").inner_text(timeout=5_000)
        except PlaywrightError:
            return ""
    wait_for(lambda: "x.k0" in (text := hovered_legend()) and "77.5" in text,
             what="the key and value in the hovered chart's legend")


def test_load_restarts_the_charts_on_a_clean_axis(app, page) -> None:
    dash, _, _ = app
    dash.runner.pause()
    page.get_by_role("tab", name="Presets").click()
    page.get_by_role("button", name="Load preset", exact=True).click()
    wait_for(lambda: dash.runner.view().t == 0.0, what="the load to restart the run")
    # No stale axis of the old run: the charts start at 0 s with the window's width.
    wait_for(lambda: chart_has(page, "last 20 s (Fig. 3", lambda d: d["t [s]"] == [0.0, 20.0]),
             what="the charts to clear")
    scale = page.evaluate("""() => Object.values(window.__viserTestpoints.uplots).map(
        x => [x.chart.scales.x.min, x.chart.scales.x.max])""")
    assert [0.0, 20.0] in scale


def settle(page, timeout_s: float = 90.0) -> None:
    """Wait out the stall a freshly loaded page has in software WebGL (seen: 20-35 s once, a few
    seconds after load, on a loaded 2-core machine), so typing starts on a responsive page."""
    end = time.monotonic() + timeout_s
    quick = 0
    while quick < 3 and time.monotonic() < end:
        t = time.monotonic()
        page.evaluate("1")
        quick = quick + 1 if time.monotonic() - t < 0.5 else 0
        time.sleep(0.3)


_TYPE_JS = """([id, values, gapMs, atMs]) => new Promise((done) => {
  const box = document.getElementById(id);
  const set = Object.getOwnPropertyDescriptor(HTMLInputElement.prototype, "value").set;
  const go = async () => {
    const t0 = performance.now();
    box.focus();
    for (const v of values) {  // what typing does: a new value, then an input event
      set.call(box, v);
      box.dispatchEvent(new Event("input", {bubbles: true}));
      // Yield between values (the page sends an edit only when it gets to run again).
      await new Promise((r) => setTimeout(r, gapMs));
    }
    done(performance.now() - t0);
  };
  setTimeout(go, atMs === null ? 0 : Math.max(0, atMs - Date.now()));
})"""


def type_into(page, handle, values: list[float], gap_ms: float = 0.0, at_ms: float | None = None):
    """Type ``values`` one after another into ``handle``'s box, inside the page (no round trip
    per value), starting at browser time ``at_ms`` (Date.now()) if given; returns the ms taken."""
    return page.evaluate(_TYPE_JS, [handle._impl.uuid, [f"{v:g}" for v in values], gap_ms, at_ms])


def _shown(page, handle) -> float:
    """The number a page's box of ``handle`` shows."""
    return float(by_id(page, handle).input_value())


def test_twenty_values_typed_into_one_gain_within_two_seconds_the_last_one_sticks(app, page) -> None:
    """The race of edits of one gain arriving in viser's callback pool while the run
    plays (the simulation thread applies each at a step; the render thread confirms them)."""
    dash, _, folder = app
    number, slider = dash.gains.controls["controller.x.k0"].handles
    show_gains(page)
    values = [61.5 + 3.0 * i for i in range(20)]  # 20 different values, the last 118.5
    seen: list[float] = []
    dash.editor.add_listener(lambda p: seen.append(p.controller.x.k0))
    dash.runner.reset()  # a fresh 60 s run: it plays all through the typing
    dash.runner.play()
    wait_for(lambda: dash.runner.view().state == "playing" and dash.runner.view().t > 0.5,
             what="the run to play")
    settle(page)
    # The 3D view is hidden while typing: without a GPU, each software-WebGL frame of it holds the
    # page's main thread for ~0.3 s, so 20 values took 6-7 s here. The race under test is the
    # server's (callback pool, simulation and render threads): the run plays and the page keeps
    # receiving every scene and chart update meanwhile.
    hidden = page.add_style_tag(content="canvas { display: none !important; }")
    t_before = dash.runner.view().t
    try:
        took_ms = type_into(page, number, values, gap_ms=30.0)
    finally:
        hidden.evaluate("e => e.remove()")
    print(f"20 values typed in {took_ms:.0f} ms while playing")
    assert took_ms < 2000.0  # within two seconds
    last = values[-1]
    wait_for(lambda: dash.runner.sim.preset.controller.x.k0 == last, timeout_s=10.0,
             what="the last value in the simulation")
    time.sleep(1.5)  # past the confirmation to every tab: nothing may jump back afterwards
    view = dash.runner.view()
    assert view.state == "playing" and view.t > t_before  # it played all along
    assert dash.editor.preset.controller.x.k0 == last
    assert dash.runner.sim.preset.controller.x.k0 == last
    applied = [c.new for c in view.changes if c.key == "controller.x.k0"]
    print(f"the server took {len(set(seen) & set(values))} of the 20 typed values, the running "
          f"simulation applied {len(set(applied) & set(values))}")
    assert len(set(seen) & set(values)) >= 10  # the edits really came one after another
    assert applied and applied[-1] == last  # the last change the run applied is the last typed
    assert _shown(page, number) == last
    thumb = by_id(page, slider).locator('[role="slider"]')
    assert float(thumb.get_attribute("aria-valuenow")) == pytest.approx(math.log10(last), abs=0.006)
    page.get_by_role("tab", name="Presets").click()
    name = row_input(page, dash.presets.name)
    name.fill("twenty-values", force=True)
    wait_for(lambda: dash.presets.name.value == "twenty-values", what="the name to arrive")
    page.get_by_role("button", name="Save preset", exact=True).click()
    path = folder / "twenty-values.toml"
    wait_for(path.exists, what="the saved file")
    assert store.load(path).controller.x.k0 == last
    page.get_by_role("tab", name="Gains").click()


def test_play_and_the_tabs_stay_in_view_while_the_y_axis_gains_are_worked(app, page) -> None:
    """At 1280 x 800 the run controls and the tab bar stay on screen with any ADRC block of the Y
    axis shown, its last control included."""
    dash, _, _ = app
    page.set_viewport_size({"width": 1280, "height": 800})
    try:
        for block, names in GROUPS:
            show_gains(page, "Y axis", block.split(" (")[0])
            for name in names:
                box = by_id(page, dash.gains.controls[f"controller.y.{name}"].handles[0])
                box.scroll_into_view_if_needed()
                assert _in_view(page, box), f"controller.y.{name}"
            for role, label in (("button", "Play"), ("button", "Pause"), ("tab", "Gains"),
                                ("tab", "Compare & tune")):
                assert _in_view(page, page.get_by_role(role, name=label, exact=True)), \
                    f"{label} scrolled away with the Y axis {block} gains shown"
    finally:
        page.set_viewport_size({"width": 1500, "height": 900})
        show_gains(page)


def _in_view(page, locator) -> bool:
    """The element lies wholly inside the viewport and is not scrolled out of its panel."""
    box = locator.bounding_box()
    size = page.viewport_size
    if box is None or box["width"] == 0:
        return False
    inside = (box["x"] >= 0 and box["y"] >= 0 and box["x"] + box["width"] <= size["width"]
              and box["y"] + box["height"] <= size["height"])
    # Scrolled out of the panel (clipped by its scroll area) is not in view either.
    hit = locator.evaluate("""e => { const r = e.getBoundingClientRect();
        const h = document.elementFromPoint(r.x + r.width / 2, r.y + r.height / 2);
        return h !== null && (e.contains(h) || h.contains(e)); }""")
    return inside and hit


def test_two_tabs_typing_different_values_at_once_agree_with_the_simulation(app, page,
                                                                           open_page) -> None:
    """Tabs agree: two tabs type different values of one gain at once; within 1 s of
    the later edit both show the value the simulation uses. That both agree is checked through
    Playwright; the time is the pages' own: each logs when its box changed (a watcher in the page,
    on the machine's clock), so a slow Playwright read of a busy page does not count."""
    dash, server, _ = app
    other = open_page(server.get_port(), 1500, 900)
    try:
        for pg in (page, other):
            show_gains(pg, "X axis", "TD")  # r is in the TD block
            settle(pg)
        handle = dash.gains.controls["controller.x.r"].handles[0]
        for pg in (page, other):
            pg.evaluate(WATCH_JS, [handle._impl.uuid])
        worst = worst_read = 0.0
        stretch = load_stretch()
        for i in range(10):
            a, b = 20.0 + i, 70.0 + i  # different values, typed within a few milliseconds
            # The two tabs type 0 to 0.27 s apart by the browser's clock, starting 0.4 s from
            # now: edits that cross on their way, as two people typing at once.
            at = page.evaluate("Date.now()") + 400.0
            apart = 30.0 * i
            for pg, v, when in ((page, a, at), (other, b, at + apart)):  # scheduled, not awaited
                pg.evaluate(f"() => {{ ({_TYPE_JS})({[handle._impl.uuid, [f'{v:g}'], 0, when]!r}); }}")
            typed = time.monotonic() + 0.4 + apart / 1000.0

            def agree() -> bool:
                used = dash.runner.sim.preset.controller.x.r
                return used in (a, b) and _shown(page, handle) == used == _shown(other, handle)

            wait_for(agree, timeout_s=10.0, what=f"both tabs to show the value in use (round {i})")
            worst_read = max(worst_read, time.monotonic() - typed)
            # When each page last changed to the value in use, by its own clock (read right after
            # both were seen to show it).
            used = dash.runner.sim.preset.controller.x.r
            # A page's watcher polls on its own timer, which a busy or background page runs late:
            # wait until each has logged the value it shows, rather than reading its log at once.
            logs: list[list[tuple[float, str]]] = [[], []]

            def logged() -> bool:
                for log, pg in zip(logs, (page, other)):
                    log.extend(take_log(pg))
                return all(any(v not in (None, "") and float(v) == used for _, v in log)
                           for log in logs)

            wait_for(logged, timeout_s=10.0, what=f"each page to log {used} (round {i})")
            shown_at = [max(t for t, v in log if v not in (None, "") and float(v) == used)
                        for log in logs]
            worst = max(worst, (max(shown_at) - (at + apart)) / 1000.0)
            time.sleep(0.2)
        print(f"tabs agreed within {worst:.2f} s by the pages' clocks, {worst_read:.2f} s through "
              f"Playwright's reads (worst of 10 rounds)")
        # The 1 s requirement: the server confirms SETTLE_S = 0.3 s after the last edit, at the
        # next render frame (0.1 s here), and each page shows it when it gets to run. A page gets
        # to run later on a loaded machine (1.055 s at load 11.6 on 2 cores), so the bound is 1 s
        # times the load per core (exactly 1 s on a quiet machine).
        stretch = max(stretch, load_stretch())
        assert worst < 1.0 * stretch, (worst, stretch)
    finally:
        other.close()


def test_load_in_the_browser_clears_the_trails_at_once(app, page) -> None:
    dash, _, _ = app
    dash.runner.play()
    wait_for(lambda: len(dash.scene.hand_trail.points) > 20, what="a trail to draw")
    dash.runner.pause()  # paused: the new run does not step, so only Load can clear the trail
    page.get_by_role("tab", name="Presets").click()
    choose(page, "Preset", "paper-experiment (built-in)")
    page.get_by_role("button", name="Load preset", exact=True).click()
    wait_for(lambda: dash.editor.loaded_name == "paper-experiment", what="the load")
    wait_for(lambda: len(dash.scene.hand_trail.points) == 1, timeout_s=2.0,
             what="the trail to clear without a step")
    assert dash.runner.view().t == 0.0
    page.get_by_role("tab", name="Gains").click()
    dash.runner.play()




def _shipped() -> dict[str, tuple[bytes, int]]:
    return {p.name: (p.read_bytes(), p.stat().st_mode) for p in (REPO / "presets").iterdir()
            if p.is_file()}


def test_a_preset_saved_in_a_checkout_validates_and_leaves_the_builtins_alone(app, page) -> None:
    dash, _, folder = app
    before = _shipped()
    page.get_by_role("tab", name="Presets").click()
    choose(page, "Preset", "paper-simulation-tuned (built-in)")
    page.get_by_role("button", name="Load preset", exact=True).click()
    wait_for(lambda: dash.editor.loaded_name == "paper-simulation-tuned", what="the load")
    # The suggested name is one Save accepts: no typing needed.
    wait_for(lambda: dash.presets.name.value == "my-paper-simulation-tuned", what="the name")
    expect(row_input(page, dash.presets.name)).to_have_value("my-paper-simulation-tuned")
    show_gains(page)
    box = by_id(page, dash.gains.controls["controller.x.k0"].handles[0])
    box.fill("150", force=True)
    box.press("Enter")
    wait_for(lambda: dash.runner.sim.preset.controller.x.k0 == 150.0, what="k0 in the sim")
    page.get_by_role("tab", name="Presets").click()
    page.get_by_role("button", name="Save preset", exact=True).click()
    path = folder / "my-paper-simulation-tuned.toml"
    wait_for(path.exists, what="the saved file")
    expect(page.locator(".mantine-Notification-root", has_text="Preset saved")).to_be_visible()
    assert path.stat().st_mode & 0o777 == 0o666 & ~_umask()
    result = subprocess.run([sys.executable, "-m", "app.cli", "validate", str(path)], cwd=REPO,
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "1 passed, 0 failed" in result.stdout
    assert _shipped() == before  # presets/ holds only what ships, unchanged
    assert folder not in (REPO / "presets").parents and folder != REPO / "presets"
    page.get_by_role("tab", name="Gains").click()


def _umask() -> int:
    old = os.umask(0)
    os.umask(old)
    return old


def test_the_full_run_view_pans_in_the_browser(app, page) -> None:
    """Span and ▶ choose the range the full-run charts show (uPlot zooms, viser gives no pan)."""
    dash, _, _ = app
    dash.runner.set_speed(20.0)
    dash.runner.play()
    wait_for(lambda: dash.runner.view().t > 25.0, what="25 s of run")
    dash.runner.pause()
    dash.runner.set_speed(1.0)
    mouse_click(page.get_by_text("Full run (drag to zoom", exact=False))
    choose(page, "Span", "10 s")

    def x_range() -> tuple[float, float] | None:
        d = uplot_series(page, "whole run (Fig. 3")
        xs = [v for v in (d or {}).get("t [s]", []) if v is not None]
        return (min(xs), max(xs)) if xs else None

    def shows(lo: float, hi: float) -> bool:
        r = x_range()
        return r is not None and r[0] >= lo - 1e-6 and r[1] <= hi + 1e-6 and r[1] - r[0] > 9.5

    wait_for(lambda: shows(0.0, 10.0), what="the first 10 s in the full-run chart")
    mouse_click(page.get_by_role("button", name="▶", exact=True))
    wait_for(lambda: shows(5.0, 15.0), what="the chart panned by half a span")
    assert dash.live.full_start.value == 5.0
    mouse_click(page.get_by_role("button", name="⏭", exact=True))
    end = dash.runner.view().history[-1, 0]
    wait_for(lambda: shows(end - 10.0, end) and abs(x_range()[1] - end) < 1e-6,
             what="the last 10 s of the run")
    choose(page, "Span", "whole run")
    wait_for(lambda: (r := x_range()) is not None and r[0] == 0.0 and abs(r[1] - end) < 1e-6,
             what="the whole run again")
    mouse_click(page.get_by_text("Full run (drag to zoom", exact=False))  # folded again


def test_tune_with_a_15_s_budget_on_a_playing_run_lowers_the_cost(app, page) -> None:
    """In the browser, with the live run playing, Tune with a 15 s budget
    reports a lower cost and offers Apply (the search runs in a child process, off the live run's
    interpreter lock, and its budget starts once that process is ready). Three gains, one seed,
    15 s tuning runs: generations fit the budget on a loaded machine, where the browser's software
    WebGL and the live run leave the child about a third of a core (3 seeds of 30 s runs were
    refused there: the first generation alone was timed at 19 s); the cost is the panel's own
    (docs/tuning.md)."""
    dash, _, _ = app
    dash.editor.replace(store.load_builtin("paper-simulation"), "paper-simulation")
    dash.runner.set_speed(1.0)
    mouse_click(page.get_by_role("button", name="Play", exact=True))
    wait_for(lambda: dash.runner.view().state == "playing", what="the run to play")
    mouse_click(page.get_by_role("tab", name="Compare & tune", exact=True))
    # One field at a time, each on the server before the next is typed, as a person types them:
    # viser's page sends GUI edits through one 50 ms throttle that keeps only the latest message,
    # so edits of three different fields within 50 ms (Playwright's pace) lose the middle one.
    seeds = by_id(page, dash.tune.seeds).locator("xpath=following-sibling::div//input")
    for box, handle, text, value in ((row_input(page, dash.tune.gains), dash.tune.gains,
                                      "r, k0, alpha", "r, k0, alpha"),
                                     (by_id(page, dash.tune.budget), dash.tune.budget, "15", 15.0),
                                     (by_id(page, dash.tune.run_length), dash.tune.run_length,
                                      "15", 15.0),
                                     (seeds, dash.tune.seeds, "1", 1)):
        box.fill(text, force=True)
        box.press("Enter")
        wait_for(lambda: handle.value == value, what=f"{handle.label} = {text} to arrive")
    apply = page.get_by_role("button", name="Apply tuned gains", exact=True)
    expect(apply).to_be_disabled()
    t_start = dash.runner.view().t
    mouse_click(page.get_by_role("button", name="Tune", exact=True))
    report = page.get_by_text(re.compile(r"Cost [0-9.]+ → [0-9.]+ px after"))
    expect(report).to_be_visible(timeout=90_000)
    before, after = (float(v) for v in re.search(r"Cost ([0-9.]+) → ([0-9.]+) px",
                                                  report.inner_text()).groups())
    result = dash.tune.result
    print(f"tuned in the browser: cost {before} -> {after} px, {result.evaluations} sets, "
          f"{result.generations} generations, {result.elapsed_s:.1f} s; the live run went "
          f"from t = {t_start:.1f} to {dash.runner.view().t:.1f} s")
    assert result.elapsed_s < 15.0 + 3.0 and not result.stopped
    assert after < before  # it made progress within its budget
    assert (before, after) == (float(f"{result.cost_before:.4g}"), float(f"{result.cost_after:.4g}"))
    expect(apply).to_be_enabled()
    view = dash.runner.view()
    assert view.t > t_start + 5.0 or view.state in ("finished", "reached")  # the run played on
    mouse_click(apply)
    wait_for(lambda: dash.editor.preset.controller.x.k0 == result.values["controller.*.k0"],
             what="the tuned gains on screen")
    wait_for(lambda: dash.runner.sim.preset.controller.x.k0 == result.values["controller.*.k0"],
             what="the tuned gains in the running simulation")
_COUNT_COLOURS = """([colours, tol]) => {
  const img = [...document.querySelectorAll('img')].find(i => i.naturalWidth >= 300);
  if (!img || !img.complete) return null;
  const c = document.createElement('canvas');
  c.width = img.naturalWidth; c.height = img.naturalHeight;
  const g = c.getContext('2d'); g.drawImage(img, 0, 0);
  const d = g.getImageData(0, 0, c.width, c.height).data;
  const n = colours.map(() => 0);
  for (let i = 0; i < d.length; i += 4)
    colours.forEach((rgb, k) => {
      if (Math.abs(d[i] - rgb[0]) < tol && Math.abs(d[i+1] - rgb[1]) < tol
          && Math.abs(d[i+2] - rgb[2]) < tol) n[k]++; });
  return [img.src, ...n];
}"""


def _image_panel(page) -> tuple[str, int, int] | None:
    """(src, hand-disc pixels, target-ring pixels) of the image-plane panel as the page shows it."""
    from app.gui.widgets import image_view as iv

    return page.evaluate(_COUNT_COLOURS, [[list(iv.HAND), list(iv.TARGET)], 40])


def _shows_start(page) -> bool:
    got = _image_panel(page)
    return got is not None and got[1] > 30 and got[2] > 10


@pytest.mark.parametrize("how", ["Reset", "Load"])
def test_reset_and_load_show_the_start_in_the_image_and_on_the_frustum(app, page, open_page,
                                                                       how) -> None:
    from app.gui.widgets import image_view as iv
    from app.gui.widgets.scene import mirrored

    dash, server, _ = app
    dash.runner.play()
    wait_for(lambda: dash.runner.view().t > 1.0, what="the run to move")
    dash.runner.pause()
    before = dash.scene._image
    if how == "Reset":
        page.get_by_role("button", name="Reset", exact=True).click()
    else:
        page.get_by_role("tab", name="Presets").click()
        choose(page, "Preset", "ibvs-circle (built-in)")
        page.get_by_role("button", name="Load preset", exact=True).click()
    wait_for(lambda: dash.runner.view().frame == 0, what=f"{how} to restart the run")
    # The image panel: hand disc and target ring of t = 0 (not only the centre cross).
    wait_for(lambda: _shows_start(page), what="the image panel to show the start")
    # The frustum: a fresh picture of the start (the server's frustum image, sent to every tab):
    # hand disc and target ring, no trail of the previous run.
    def frustum_shows_start() -> bool:
        if dash.scene._image is before:
            return False
        frustum = mirrored(dash.scene.frustum.image).astype(int)
        near = lambda rgb: (np.abs(frustum - rgb).max(axis=2) < 40).sum()  # noqa: E731
        return near(iv.HAND) > 5 and near(iv.TARGET) > 3 and near(iv.HAND_TRAIL) < near(iv.HAND)

    wait_for(frustum_shows_start, what="a fresh frustum picture of the start")
    # A tab opened now sees the start as well.
    other = open_page(server.get_port(), 1280, 800)
    try:
        wait_for(lambda: _shows_start(other), what="a new tab to show the start")
    finally:
        other.close()
    if how == "Load":
        page.get_by_role("tab", name="Gains").click()
