"""The compared run (app.runtime.runner's compared track + app.gui.panels.compare): lockstep,
same noise, drawn, tabled.

The reference is built independently of app.runtime.runner.compared_preset: the live preset's TOML
data with the controller table of the comparison preset put in, validated, and stepped by a plain
Simulation.
"""

from __future__ import annotations

import time

import numpy as np

from helpers import FakeEvent, RecordingClient, press
from handeye_core import presets as store
from handeye_core.params import Preset
from handeye_core.sim import Simulation

from app.runtime.runner import Runner
from app.gui.dashboard import Dashboard
from app.gui.widgets.controls import SETTLE_S


def reference(live: Preset, compare: Preset) -> Preset:
    data = store.to_dict(live)
    data["controller"] = store.to_dict(compare)["controller"]
    return store.preset_from_dict(data, "reference")


def test_the_compared_run_equals_a_plain_simulation_of_its_preset_step_for_step() -> None:
    live = store.load_builtin("paper-simulation")
    ibvs = store.load_builtin("ibvs-circle")
    r = Runner(live)
    r.set_compared(ibvs.controller, "ibvs-circle")
    r.play()
    for _ in range(4):
        r.tick(0.02)
    # A live change of the noise and the camera mid-run reaches the compared run too.
    changed = store.preset_from_dict(store.to_dict(live), "t", {"noise.sigma_px": 2.0,
                                                                 "camera.translation_mm.0": 60.0})
    at = r.view().frame
    r.publish(changed)
    for _ in range(3):
        r.tick(0.02)
    v = r.view(window_s=10.0, max_rows=100_000)
    assert v.compared is not None and v.compared.name == "ibvs-circle"
    assert len(v.compared.rows) == len(v.rows) == v.frame  # lockstep: same step count
    ref = Simulation(reference(live, ibvs), record=True)
    for _ in range(at):
        ref.step()
    ref.set_params(reference(changed, ibvs))
    for _ in range(v.frame - at):
        ref.step()
    np.testing.assert_array_equal(v.compared.rows, np.array(ref.rows))
    # Same scenario and noise: the target columns agree, the controllers (and u) do not.
    cols = slice(5, 7)  # p_ref_x, p_ref_y
    np.testing.assert_array_equal(v.compared.rows[:, cols], v.rows[:, cols])
    assert not np.array_equal(v.compared.rows[:, 7], v.rows[:, 7])
    assert v.compared.preset.controller.kind == "ibvs" and v.preset.controller.kind == "adrc"


def test_choosing_a_comparison_restarts_both_and_none_removes_it() -> None:
    live = store.load_builtin("paper-simulation")
    r = Runner(live)
    r.play()
    r.tick(0.05)
    assert r.view().t > 0
    r.set_compared(store.load_builtin("ladrc-circle").controller, "ladrc-circle")
    r.tick(0.0)
    v = r.view()
    assert v.t == 0.0 and v.compared is not None and len(v.compared.rows) == 0
    r.tick(0.02)
    assert r.view().compared.metrics.steps == r.view().metrics.steps > 0
    r.set_compared(None)
    r.tick(0.0)
    assert r.view().compared is None


def test_compare_dropdown_draws_the_compared_run_and_adds_a_metrics_column(
        dash: Dashboard, client: RecordingClient) -> None:
    panel = dash.compare
    assert panel.dropdown.options[0] == "none"
    assert "broyden-circle (built-in)" in panel.dropdown.options
    panel.dropdown.value = "broyden-circle (built-in)"
    dash.runner.play()
    dash.runner.tick(0.1)
    view = dash.render_once()
    assert view.compared is not None and view.compared.name == "broyden-circle"
    table = dash.live.metrics.content
    assert "broyden-circle (broyden)" in table and "live (adrc)" in table
    header = table.split("\n\n")[1].splitlines()[0]
    assert header.count("|") == 4  # metric | live | compare
    assert dash.scene.compared_hand.visible
    assert len(dash.live.error_plot.data) == 6
    assert dash.live.error_plot.series[3]["label"] == "broyden-circle x"
    # The compared run's hand ring is drawn in the image plane (pixels of its colour appear).
    from app.gui.widgets.image_view import COMPARED_HAND
    img = dash.image_of(view)
    assert (img == np.array(COMPARED_HAND, np.uint8)).all(axis=-1).any()
    panel.dropdown.value = "none"
    dash.runner.tick(0.0)
    view = dash.render_once()
    assert view.compared is None and not dash.scene.compared_hand.visible
    assert all("broyden" not in s["label"] for s in dash.live.error_plot.series)


def test_a_broken_comparison_preset_is_refused_and_nothing_changes(
        dash: Dashboard, client: RecordingClient, tmp_path) -> None:
    good = store.builtin_text("ibvs-circle")
    (tmp_path / "broken.toml").write_text(good.replace("gain = 5.0", "gain = -1.0", 1))
    dash.presets.refresh()
    assert "broken" in dash.compare.dropdown.options
    assert not dash.compare.choose("broken", client)
    title, body = client.notes[-1]
    assert "broken" in title and "controller.ibvs.gain" in body
    assert dash.compare.dropdown.value == "none"
    dash.runner.tick(0.0)
    assert dash.runner.view().compared is None


def test_a_refused_browser_choice_is_put_back_once_it_settled_not_from_its_own_callback(
        dash: Dashboard, client: RecordingClient, tmp_path) -> None:
    (tmp_path / "broken.toml").write_text(
        store.builtin_text("ibvs-circle").replace("gain = 5.0", "gain = -1.0", 1))
    dash.presets.refresh()
    panel = dash.compare
    sent: list[str] = []
    panel.dropdown.on_update(lambda e: sent.append(panel.dropdown.value))
    panel.dropdown._impl.value = "broken"  # what a tab's choice does, then its callbacks
    press(panel.dropdown, client)
    assert "broken" in client.notes[-1][0]
    assert panel.dropdown.value == "broken" and sent == ["broken"]  # not written back in flight
    t = time.monotonic()
    assert not panel.confirm(t)  # still within SETTLE_S of the refused choice
    assert panel.confirm(t + SETTLE_S + 0.01)
    assert panel.dropdown.value == "none" and panel.current == "none"
    assert not panel.confirm(t + 2 * SETTLE_S)  # owed once
    dash.runner.tick(0.0)
    assert dash.runner.view().compared is None


def test_a_live_reset_and_a_new_scenario_keep_the_compared_run_in_sync(dash: Dashboard) -> None:
    dash.compare.choose("ibvs-circle (built-in)", FakeEvent(None).client)
    dash.setup.controls["scenario.kind"].handles[0].value = "square"
    dash.runner.play()
    dash.runner.tick(0.05)
    v = dash.runner.view()
    assert v.compared.preset.scenario == v.preset.scenario
    assert v.compared.preset.scenario.kind == "square"
    assert v.compared.metrics.steps == v.metrics.steps
