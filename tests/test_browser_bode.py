"""The live Bode view and the bandwidths in a real browser: a gain typed in the page re-measures
the view the page shows (its charts drawn on canvases, its line up to date) and the bandwidths
under the Controller dropdown show the typed ω_c."""

from __future__ import annotations

import re

import pytest

from helpers import browser_marks, by_id, click_until, served_dashboard, wait_for
from test_browser import settle

pytestmark = browser_marks()


@pytest.fixture(scope="module")
def app(tmp_path_factory):
    with served_dashboard(tmp_path_factory.mktemp("presets"), "ladrc-circle", autoplay=True,
                          live_bode=True) as started:
        yield started


@pytest.fixture(scope="module")
def page(app, open_page):
    return open_page(app[1].get_port(), 1500, 1000)


def _line(page) -> str:
    return page.get_by_text(re.compile("^Bode: ")).first.inner_text()


def test_a_typed_gain_re_measures_the_view_and_the_bandwidths_show_it(app, page) -> None:
    dash, _ = app
    b = dash.bode
    settle(page)
    wait_for(lambda: b.live.up_to_date and b.result is not None, timeout_s=180,
             what="the first Bode view")
    wait_for(lambda: "up to date" in _line(page), timeout_s=60, what="the page's first view")
    first = b.result
    for title in ("Gain, reference → image x (dB re 1 px/px)",
                  "Phase, reference → image x (deg)"):
        chart = page.get_by_text(title, exact=True).first
        chart.wait_for(state="attached")
        canvas = chart.locator("xpath=ancestor::div[.//canvas][1]//canvas").first

        def drawn() -> bool:  # laid out: under load uPlot sizes its canvas a moment later
            box = canvas.bounding_box()
            return box is not None and box["width"] > 100 and box["height"] > 50

        wait_for(drawn, timeout_s=30, what=f"the chart {title!r} drawn")
    tab = page.get_by_role("tab", name="Gains", exact=True)
    click_until(tab, lambda: tab.get_attribute("aria-selected") == "true", what="the Gains tab")
    box = by_id(page, dash.gains.baseline_controls["controller.ladrc.x.omega_c"].handles[0])
    box.fill("17", force=True)
    box.press("Enter")
    wait_for(lambda: dash.editor.preset.controller.ladrc.x.omega_c == 17.0, timeout_s=30,
             what="the typed omega_c")
    wait_for(lambda: b.result.id > first.id and b.live.up_to_date, timeout_s=120,
             what="the view of omega_c = 17")
    assert b.result.measured.gain_db != first.measured.gain_db
    wait_for(lambda: "up to date" in _line(page), timeout_s=60, what="the page's new view")
    table = page.get_by_text(re.compile("^Bandwidths")).first.locator(
        "xpath=ancestor::div[.//table][1]//table").first
    wait_for(lambda: "17" in table.inner_text(), timeout_s=30, what="the bandwidths' ω_c")
