"""Maps that can be read and results that belong to their preset, in a real browser.

One dashboard on paper-simulation with the live robustness map and the live margins on, one page
at 1280 x 800. The maps' colour scale is changed from the page ("Map colour top px" of the live
map, "Map colours" / "Map colour top" of the sweep heat map) and the pictures are redrawn on the
new scale, with no new computation. Then every result the dashboard makes (pinned reference,
comparison run, Tune, Sweep, Robustness study, live map, live margins, a Kick) is produced, and
another preset is loaded from the Presets tab: each result is cleared, or shown labelled with the
preset it was made on, and no Δ is shown between different set-ups.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np
import pytest

from handeye_core import presets as store
from helpers import (RecordingClient, browser_marks, choose, click_until, mouse_click, press,
                     row_input, served_dashboard, wait_for)
from test_browser import settle

pytestmark = browser_marks()

#: Where the screenshots go (looked at while writing the test; kept when set).
SHOTS = Path(os.environ.get("HANDEYE_SHOTS", tempfile.mkdtemp()))


def _small_map(dash) -> None:
    r = dash.robustness
    with dash.editor.syncing():  # a small map, quick on a loaded machine
        r.yaw.value, r.pitch.value = "-20:20:3", "-20:20:3"


@pytest.fixture(scope="module")
def app(tmp_path_factory):
    with served_dashboard(tmp_path_factory.mktemp("presets"), autoplay=True,
                          live_robustness=True, live_margins=True,
                          before_start=_small_map) as started:
        yield started


@pytest.fixture(scope="module")
def page(app, open_page):
    return open_page(app[1].get_port(), 1280, 800)


def _text(page) -> str:
    return page.locator("body").inner_text()


def _type(page, handle, value: str) -> None:
    box = row_input(page, handle).first
    box.evaluate("e => e.scrollIntoView({block: 'center'})")
    box.fill(value, force=True)
    box.press("Enter")


def _open(page, tab: str, folder: str | None = None) -> None:
    t = page.get_by_role("tab", name=tab, exact=True)
    click_until(t, lambda: t.get_attribute("aria-selected") == "true", f"the {tab} tab")
    if folder is not None:
        head = page.get_by_text(folder, exact=True).first
        if not page.get_by_text("Map colours", exact=True).first.is_visible():
            mouse_click(head)


def test_the_maps_colour_scales_change_from_the_page(app, page) -> None:
    dash, _ = app
    r = dash.robustness
    settle(page)
    wait_for(lambda: r.result is not None and r.map.up_to_date, timeout_s=180,
             what="the first live map")
    wait_for(lambda: "0.3 (dark) to 30 px" in _text(page), timeout_s=30,
             what="the page to state the live map's default scale")
    before, result = r.image.image.copy(), r.result
    _type(page, r.colour_top, "3")
    wait_for(lambda: "0.03 (dark) to 3 px" in _text(page), timeout_s=30,
             what="the page to state the new scale")
    assert r.result is result and not np.array_equal(r.image.image, before)  # redrawn, not rerun
    assert "(bold: nominal)" in _text(page) and "pitch \\ yaw" in _text(page)  # the table
    page.get_by_text("Map colour top px", exact=True).first.evaluate(
        "e => e.scrollIntoView({block: 'start'})")
    page.screenshot(path=str(SHOTS / "live-map-colour-top-3px.png"))
    _type(page, r.colour_top, "30")
    wait_for(lambda: "0.3 (dark) to 30 px" in _text(page), timeout_s=30, what="the default back")

    s = dash.sweep
    with dash.editor.syncing():
        s.key1.value, s.key2.value = "controller.*.k0", "controller.x.r"
        s.points.value, s.run_length.value = 4, 12.0
    s._set_range(1)
    s._set_range(2)
    client = RecordingClient(dash.server.gui)
    assert s.start(client), client.notes
    wait_for(lambda: s.outcome is not None, timeout_s=180, what="the sweep")
    _open(page, "Compare & tune", "Sweep heat map")
    wait_for(lambda: "colour (fixed): 0.3 (dark) → 30 (yellow and above)" in _text(page),
             timeout_s=30, what="the sweep's fixed default scale in the page")
    out, before = s.outcome, s.image.image.copy()
    _type(page, s.colour_top, "3")
    wait_for(lambda: "colour (fixed): 0.03 (dark) → 3 (yellow and above)" in _text(page),
             timeout_s=30, what="the sweep's new top in the page")
    assert s.outcome is out and not np.array_equal(s.image.image, before)
    page.get_by_text("Map colours", exact=True).first.evaluate(
        "e => e.scrollIntoView({block: 'start'})")
    page.screenshot(path=str(SHOTS / "sweep-colour-top-3px.png"))
    choose(page, "Map colours", "this map's range")
    g = out.grid[np.isfinite(out.grid)]
    wait_for(lambda: f"colour (this map's range): {g.min():.3g} (dark)" in _text(page),
             timeout_s=30, what="the sweep on its own range")
    page.screenshot(path=str(SHOTS / "sweep-own-range.png"))


def test_load_of_another_preset_leaves_no_result_of_the_one_before(app, page) -> None:
    dash, _ = app
    client = RecordingClient(dash.server.gui)
    wait_for(lambda: dash.sweep.outcome is not None, timeout_s=60, what="the sweep (test 1)")
    # the other results: pin, comparison run, tune (stopped after its first results), study,
    # a kick; the live map and margins of paper-simulation
    dash.runner.pin()
    wait_for(lambda: dash.runner.view().reference is not None, timeout_s=30, what="the pin")
    dash.compare.dropdown.value = "ibvs-circle (built-in)"  # as the page's choice does
    wait_for(lambda: dash.runner.compared is not None, timeout_s=30, what="the comparison run")
    t = dash.tune
    with dash.editor.syncing():
        t.gains.value, t.budget.value, t.seeds.value, t.run_length.value = "k0", 600.0, 1, 11.0
    assert t.start(client), client.notes
    st = dash.study
    with dash.editor.syncing():
        st.names.value, st.yaw.value, st.pitch.value = "live", "-20:20:3", "0:10:2"
        st.run_length.value = 11.0
    wait_for(lambda: "generation" in t.status.content or t.result is not None, timeout_s=180,
             what="the tune's first generation")
    t.job.stop()
    wait_for(lambda: t.result is not None, timeout_s=120, what="the tune's result")
    assert st.start(client), client.notes
    wait_for(lambda: st.outcome is not None, timeout_s=180, what="the study")
    dash.disturbance._on_kick()
    assert dash.disturbance.status.content.startswith("kicked")
    wait_for(lambda: dash.margins.result is not None and dash.robustness.result is not None,
             timeout_s=240, what="the live margins and map")
    shown = _text(page)
    assert "runs in" in st.status.content and "Cost" in t.status.content
    wait_for(lambda: "pinned" in _text(page) and "ibvs-circle" in _text(page), timeout_s=30,
             what="the pinned and compared columns in the page")
    assert "kicked" in shown or "kicked" in dash.disturbance.status.content

    _open(page, "Presets")
    choose(page, "Preset", "square-arm (built-in)")
    click_until(page.get_by_role("button", name="Load preset", exact=True),
                lambda: dash.editor.loaded_name == "square-arm", "the load of square-arm")
    page.screenshot(path=str(SHOTS / "after-load.png"))
    view = dash.runner.view()
    assert view.reference is None  # the pin is gone, and with it every Δ
    # Results on the Compare & tune tab: cleared (tune, sweep) or labelled (study).
    assert dash.tune.result is None and dash.sweep.outcome is None
    _open(page, "Compare & tune")
    wait_for(lambda: "Cleared by Load of square-arm: the last tuning result was of "
             "paper-simulation" in _text(page), timeout_s=30, what="the tune's cleared line")
    assert not dash.sweep.image.visible
    assert "Cleared by Load of square-arm: the last sweep was around paper-simulation" \
        in dash.sweep.status.content.replace("**", "")
    assert "Made before the Load of square-arm" in st.status.content
    # The comparison run now runs square-arm's task with ibvs-circle's controller: one set-up.
    compared = dash.runner.compared
    assert compared is not None and compared.name == "ibvs-circle"
    live = store.load_builtin("square-arm")
    assert compared.sim.preset.scenario == live.scenario and compared.sim.preset.camera == \
        live.camera
    table = page.locator("table").filter(has_text="tuner cost").first.inner_text()
    assert "pinned" not in table and "Δ vs pinned" not in table
    assert "ibvs-circle" in table
    assert page.get_by_label("Compare with", exact=True).input_value() == "ibvs-circle (built-in)"
    # The live map and margins: hidden until square-arm's come, which then are square-arm's.
    r, m = dash.robustness, dash.margins
    assert r.result is None or r.result.id == r.map.latest_id
    assert m.result is None or m.result.id == m.live.latest_id
    if r.result is None:
        assert not r.image.visible and r.table.content == ""
        assert "the map of square-arm" in r.state.content.replace("**", "")
    assert dash.disturbance.status.content == ""
    wait_for(lambda: r.result is not None and r.map.up_to_date, timeout_s=240,
             what="square-arm's map")
    assert r.image.visible
    wait_for(lambda: page.get_by_text("Steady RMS over camera poses").first.is_visible()
             and "Robustness map: up to date" in _text(page).replace("*", ""), timeout_s=30,
             what="the page to show square-arm's map")
    assert f"worst {r.result.summary['worst_steady_rms_px']:.3g} px" in _text(page)
    page.get_by_text("Map colour top px", exact=True).first.evaluate(
        "e => e.scrollIntoView({block: 'start'})")
    page.screenshot(path=str(SHOTS / "after-load-map.png"))
