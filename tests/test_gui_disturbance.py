"""The dashboard's Disturbances tab: Kick adds an event from now on, and the estimate chart."""

from __future__ import annotations

import numpy as np

from app.gui.dashboard import Dashboard
from app.gui.panels.disturbance import chart_data
from handeye_core import session as ses
from handeye_core.params import DISTURBANCE_FIELDS, DisturbanceParams
from helpers import press


def _advance(d: Dashboard, seconds: float) -> None:
    d.runner.play()
    d.runner.set_speed(20.0)
    for _ in range(int(seconds / 0.05)):
        d.runner.tick(0.05 / 20.0 * 20.0)


def test_the_kick_controls_are_the_models_fields_per_kind(dash: Dashboard) -> None:
    panel = dash.disturbance
    for kind, uses in DISTURBANCE_FIELDS.items():
        panel.kind.value = kind
        panel._show_fields()
        shown = {n for n, h in panel.inputs.items() if h.visible}
        assert shown <= set(uses) and set(uses) - shown <= {"frequency_hz"}
        assert set(panel.inputs) <= set(DisturbanceParams.model_fields)


def test_kick_adds_an_event_starting_now_that_the_run_applies_and_the_session_keeps(
        dash: Dashboard, client) -> None:
    d, panel = dash, dash.disturbance
    _advance(d, 1.0)
    view = d.runner.view()
    panel.update(view)
    t_kick = view.t
    panel.kind.value = "input"
    panel._show_fields()
    panel.inputs["amplitude_mm_s"].value = (0.0, 80.0, 0.0)
    panel.inputs["t1_s"].value = 0.5
    press(panel.kick, client)
    assert "kicked: input" in panel.status.content
    d.runner.tick(0.0)
    (ev,) = d.runner.sim.preset.disturbance
    assert ev.kind == "input" and ev.t0_s == round(t_kick, 9)
    assert abs(ev.t1_s - (t_kick + 0.5)) < 1e-6
    _advance(d, 1.0)
    (m,) = d.runner.sim.metrics().events  # the kernel folds the event's window
    assert m.kind == "input" and m.peak_px is not None
    # the session records it as a preset change: a replay gives the same run
    rec = d.runner.session.session()
    text = ses.dumps(rec)
    assert "disturbance" in text


def test_a_ninth_kick_is_refused_with_why(dash: Dashboard, client) -> None:
    d, panel = dash, dash.disturbance
    panel.kind.value = "dropout"
    panel._show_fields()
    panel.inputs["t1_s"].value = 0.01
    for i in range(8):
        panel._t = 0.1 * (i + 1)
        press(panel.kick, client)
    d.runner.tick(0.0)
    assert len(d.editor.preset.disturbance) == 8
    press(panel.kick, client)
    assert "at most 8 events" in panel.status.content
    assert len(d.editor.preset.disturbance) == 8


def test_the_chart_shows_estimate_and_truth_and_says_when_there_is_no_observer(
        dash: Dashboard) -> None:
    d, panel = dash, dash.disturbance
    _advance(d, 2.0)
    view = d.runner.view()
    data = chart_data(view)
    assert data is not None and len(data) == 5 and all(np.all(np.isfinite(a)) for a in data)
    panel.update(view)
    assert "no disturbance observer" not in panel.note.content
    d.editor.change({"controller.kind": "ibvs"})
    d.runner.tick(0.0)
    panel.update(d.runner.view())
    assert "`ibvs` has no disturbance observer" in panel.note.content
