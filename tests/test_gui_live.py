"""The live metrics readout against the headless run of the same preset."""

from __future__ import annotations

import math
import re
import time

import numpy as np

import pytest

from app.gui.panels.live import FULL_PERIOD_S, metrics_markdown
from app.runtime.runner import Runner
from handeye_core.presets import load_builtin
from handeye_core.sim import Simulation


def _cell(table: str, row: str) -> str:
    line = next(line for line in table.splitlines() if line.startswith(f"| {row} |"))
    return line.split("|")[2].strip()


def test_a_step_task_follows_one_rule_for_reached_catch_up_and_error_now():
    preset = load_builtin("paper-experiment")
    headless = Simulation(preset).run()  # the headless run is the reference
    reference, trace = headless.metrics, headless.trace
    runner = Runner(preset)
    runner.play()
    for _ in range(100):
        runner.tick(0.5)
    view = runner.view()
    assert view.status == "reached"
    text = metrics_markdown(view.metrics, view)
    assert _cell(text, "state") == "reached"
    assert float(_cell(text, "reached = catch-up [s]")) == pytest.approx(reference.reach_s)
    assert "| catch-up [s] |" not in text  # one rule: no second, disagreeing catch-up
    error = float(re.sub(r"[^\d.]", "", _cell(text, "error now ‖pm − p*‖ [px]")))
    # The stop rule's own quantity, from the headless trace's last row.
    last_measured = math.hypot(trace["pm_x"][-1] - trace["p_ref_x"][-1],
                               trace["pm_y"][-1] - trace["p_ref_y"][-1])
    assert error == pytest.approx(last_measured, rel=1e-2)
    assert error < preset.scenario.steps.reach_px


def test_a_step_task_not_yet_reached_says_so_in_every_row():
    preset = load_builtin("paper-experiment")
    runner = Runner(preset)
    runner.play()
    runner.tick(0.2)
    view = runner.view()
    text = metrics_markdown(view.metrics, view)
    assert _cell(text, "reached = catch-up [s]") == "not yet"
    assert view.status == "running"


def test_a_circle_has_no_reach_row():
    runner = Runner(load_builtin("paper-simulation"))
    runner.play()
    runner.tick(0.2)
    view = runner.view()
    text = metrics_markdown(view.metrics, view)
    assert "reached" not in text and "| catch-up [s] |" in text


def test_the_table_and_the_status_line_show_the_same_state(dash):
    dash.runner.play()
    dash.runner.tick(0.2)
    dash.runner.pause()
    dash.runner.tick(0.0)
    view = dash.render_once()
    assert view.state == "paused"
    assert _cell(dash.live.metrics.content, "state") == "paused"
    assert "· paused ·" in dash.run.status.content
    dash.runner.play()
    dash.runner.tick(0.05)
    view = dash.render_once()
    assert _cell(dash.live.metrics.content, "state") == "playing"
    assert "· playing ·" in dash.run.status.content


def test_a_change_gets_a_since_column_and_a_marker_line(dash):
    from app.gui.panels.live import chart_arrays

    dash.runner.play()
    dash.runner.tick(0.2)
    dash.editor.change({"controller.x.k0": 150.0})
    dash.runner.tick(0.2)
    view = dash.render_once()
    header = dash.live.metrics.content.splitlines()[2]
    assert f"since {view.changes[-1].t_s:.1f} s" in header
    e, _ = chart_arrays(view.rows, view, None, None, ("controller.x.k0",), 20.0)
    x, comb, k0 = e[0], e[3], e[4]
    up = np.flatnonzero(comb > 1.0)
    assert len(up) == 1 and x[up[0]] == pytest.approx(view.changes[-1].t_s)
    assert np.all(np.diff(x) >= 0)  # uPlot needs sorted x
    assert k0[0] == 60.0 and k0[up[0]] == 150.0 and k0[-1] == 150.0
    assert "x.k0 60 → 150" in dash.live.reference_text.content


def test_the_full_run_charts_pan_over_a_chosen_span(dash, client):
    """Span and From t choose the range of the full-run charts; ◀ ▶ move it by half a span and
    stay inside the run; the drawn x values are the run's own sample times in that range."""
    from helpers import press

    live = dash.live
    dash.runner.play()
    for _ in range(300):  # 30 simulated seconds
        dash.runner.tick(0.1)
    dash.render_once()
    t_end = dash.runner.view().history[-1, 0]  # the last kept (decimated) row of the whole run
    assert t_end > 29.0
    whole = np.asarray(live.full_error.data[0])
    assert whole[0] == 0.0 and whole[-1] == pytest.approx(t_end)
    live.full_span.value = "10 s"
    assert live.full_start.visible and live.full_pan.visible
    live.full_start.value = 5.0
    dash.render_once()
    x = np.asarray(live.full_error.data[0])
    assert x[0] >= 5.0 - 1e-9 and x[-1] <= 15.0 + 1e-9 and x[-1] - x[0] > 9.9
    hist_t = dash.runner.view().history[:, 0]
    inside = hist_t[(hist_t >= 5.0 - 1e-9) & (hist_t <= 15.0 + 1e-9)]
    assert np.isin(inside, x).all()  # every kept sample of the span is drawn (no decimation)

    def pan(button: str) -> None:
        live.full_pan._impl.value = button  # what a tab's click sends, then its callbacks
        press(live.full_pan, client)
        dash.render_once()

    pan("▶")
    x = np.asarray(live.full_error.data[0])
    assert live.full_start.value == 10.0 and x[0] >= 10.0 - 1e-9 and x[-1] <= 20.0 + 1e-9
    pan("⏭")  # to the end: the last 10 s of the run, following it as the run goes on
    x = np.asarray(live.full_error.data[0])
    assert x[-1] == t_end and x[0] >= t_end - 10.0 - 1e-9
    pan("▶")  # past the end: stays
    assert np.asarray(live.full_error.data[0])[-1] == t_end
    pan("◀")  # half a span back from the end
    x = np.asarray(live.full_error.data[0])
    assert x[0] >= t_end - 15.0 - 0.1 and x[-1] <= t_end - 5.0 + 0.1
    pan("⏭")
    for _ in range(20):  # 2 s more
        dash.runner.tick(0.1)
    time.sleep(FULL_PERIOD_S)  # the full-run charts are resent at most this often
    dash.render_once()
    assert np.asarray(live.full_error.data[0])[-1] == dash.runner.view().history[-1, 0] > t_end
    pan("⏮")
    assert live.full_start.value == 0.0 and np.asarray(live.full_error.data[0])[-1] <= 10.0 + 1e-9
    live.full_span.value = "whole run"
    dash.render_once()
    x = np.asarray(live.full_error.data[0])
    assert x[0] == 0.0 and x[-1] == dash.runner.view().history[-1, 0]
    assert not live.full_start.visible and not live.full_pan.visible
