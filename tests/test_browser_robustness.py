"""The live Robustness map in a real browser: a gain typed in the page updates the map
the page shows, a burst of typed values computes only the last one, and the live run keeps its
speed meanwhile (the map is computed in a worker process)."""

from __future__ import annotations

import re
import time

import pytest

from app.runtime.robust_map import DEBOUNCE_S
from helpers import browser_marks, by_id, served_dashboard, show_gains, wait_for
from test_browser import settle, type_into

pytestmark = browser_marks()


@pytest.fixture(scope="module")
def app(tmp_path_factory):
    with served_dashboard(tmp_path_factory.mktemp("presets"), autoplay=True,
                          live_robustness=True) as started:
        yield started


@pytest.fixture(scope="module")
def page(app, open_page):
    return open_page(app[1].get_port(), 1280, 800)


def _line(page) -> str:
    return page.get_by_text(re.compile("Robustness map:")).first.inner_text()


def _shown_worst(page) -> float | None:
    m = re.search(r"worst ([0-9.e+]+) px", _line(page))
    return float(m.group(1)) if m else None


def _rate(dash, seconds: float) -> float:
    """Simulated seconds per wall second of the live run over ``seconds``."""
    t0, w0 = dash.runner.view().t, time.monotonic()
    time.sleep(seconds)
    return (dash.runner.view().t - t0) / (time.monotonic() - w0)


def test_typed_gains_update_the_map_a_burst_computes_the_last_and_the_run_keeps_speed(
        app, page) -> None:
    dash, _ = app
    r = dash.robustness
    dash.runner.set_speed(1.0)
    settle(page)
    wait_for(lambda: r.map.up_to_date and r.result is not None, timeout_s=120,
             what="the first map")
    wait_for(lambda: "up to date" in _line(page), timeout_s=30, what="the page's first map")
    first = r.result
    show_gains(page)
    box = by_id(page, dash.gains.controls["controller.x.k0"].handles[0])
    box.fill("20", force=True)  # a weak gain: the map changes visibly
    box.press("Enter")
    wait_for(lambda: r.result.id > first.id and r.map.up_to_date, timeout_s=60,
             what="the map of k0 = 20")
    assert r.result.summary != first.summary
    wait_for(lambda: _shown_worst(page) == float(f"{r.result.summary['worst_steady_rms_px']:.3g}")
             and "up to date" in _line(page), timeout_s=30, what="the page to show the new map")
    before = _rate(dash, 3.0)  # the live run with the map idle
    done, shown = r.map.counts.done, r.map.counts.shown
    t0, w0 = dash.runner.view().t, time.monotonic()
    values = [30.0, 40.0, 50.0, 60.0, 70.0]
    # When each typed value reached the editor (the map's request follows at once): a page
    # stalled between two values longer than the debounce lets the worker finish the map of the
    # earlier one (0.07 s on a quiet machine) before the next arrives.
    arrivals: list[tuple[float, float]] = []
    dash.editor.add_listener(lambda p: arrivals.append((time.monotonic(), p.controller.x.k0)))
    type_into(page, dash.gains.controls["controller.x.k0"].handles[0], values, gap_ms=20)
    wait_for(lambda: dash.editor.preset.controller.x.k0 == 70.0, timeout_s=30,
             what="the last value on screen")
    last = r.map.latest_id
    wait_for(lambda: r.map.up_to_date and r.result.id >= last, timeout_s=60,
             what="the map of the last value")
    during = (dash.runner.view().t - t0) / (time.monotonic() - w0)
    wait_for(lambda: "up to date" in _line(page) and _shown_worst(page) == float(
        f"{r.result.summary['worst_steady_rms_px']:.3g}"), timeout_s=30,
        what="the page to show the last map")
    print(f"burst: maps finished {r.map.counts.done - done}, superseded so far "
          f"{r.map.counts.superseded}; live run {before:.2f} x real time with the map idle, "
          f"{during:.2f} x while it recomputed")
    times = [t for t, k0 in arrivals if k0 in values]
    quiet = sum(1 for a, b in zip(times, times[1:]) if b - a >= DEBOUNCE_S)
    finished = r.map.counts.done - done
    # One map for the burst, plus at most one per pause longer than the debounce; the last shown
    # is the last value's.
    assert 1 <= finished <= 1 + quiet, (r.map.counts, quiet, times)
    assert 1 <= r.map.counts.shown - shown <= 1 + quiet and r.result.id >= last, r.map.counts
    assert during >= 0.7 * before
