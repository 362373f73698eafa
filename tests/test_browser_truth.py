"""Panels that never mislead, in a real browser: undefined figures say why, and a pinned
reference or a result never outlives the preset it was made on.

One dashboard on paper-simulation (60 s runs, steady window from t = 10 s), one page at
1280 x 800, driven as a user does: Pin, Load from the Presets tab, read the metrics table.
"""

from __future__ import annotations

import pytest

from helpers import browser_marks, choose, click_until, served_dashboard, wait_for

pytestmark = browser_marks()


@pytest.fixture(scope="module")
def app(tmp_path_factory):
    with served_dashboard(tmp_path_factory.mktemp("presets")) as started:
        yield started


@pytest.fixture(scope="module")
def page(app, open_page):
    _, server = app
    return open_page(server.get_port(), 1280, 800)


def _table_text(page) -> str:
    """The metrics table as the page shows it (its header row names the runs)."""
    table = page.locator("table").filter(has_text="tuner cost").first
    table.wait_for(state="visible", timeout=60_000)
    return table.inner_text()


def _load(page, dash, name: str) -> None:
    page.get_by_role("tab", name="Presets").click()
    choose(page, "Preset", f"{name} (built-in)")
    click_until(page.get_by_role("button", name="Load preset", exact=True),
                lambda: dash.editor.loaded_name == name, f"the load of {name}")


def test_a_young_run_reads_settling_and_a_pin_does_not_survive_load(app, page) -> None:
    dash, _ = app
    wait_for(lambda: 1.0 < dash.runner.view().t, timeout_s=60.0, what="the run to play")
    assert dash.runner.view().t < 10.0
    wait_for(lambda: "settling (until t = 10 s)" in _table_text(page), timeout_s=30.0,
             what="the settling cells")
    assert "1e+03" not in _table_text(page)
    click_until(page.get_by_role("button", name="Pin response", exact=True),
                lambda: dash.runner.view().reference is not None, "the pin")
    wait_for(lambda: "pinned" in _table_text(page), timeout_s=30.0, what="the pinned column")
    _load(page, dash, "square-arm")
    wait_for(lambda: "pinned" not in _table_text(page), timeout_s=30.0,
             what="the pinned column to go")
    assert dash.runner.view().reference is None
    assert "Δ vs pinned" not in _table_text(page)


def test_a_run_shorter_than_the_steady_window_says_so(app, page) -> None:
    dash, _ = app
    _load(page, dash, "paper-experiment")  # a step task that stops on reaching, at about 1.6 s
    dash.runner.play()
    wait_for(lambda: dash.runner.view().status == "reached", timeout_s=60.0, what="the reach")
    wait_for(lambda: "ends before the steady window" in _table_text(page), timeout_s=30.0,
             what="the no-window cells")
    assert "1e+03" not in _table_text(page)
