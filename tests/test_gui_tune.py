"""The tune panel (app.gui.panels.tune) through its GUI handles: run, stop, apply, save with provenance."""

from __future__ import annotations

import dataclasses
import time

import pytest

from app.gui.dashboard import Dashboard
from app.gui.panels.tune import tune_keys
from helpers import RecordingClient, press, wait_for
from handeye_core import presets as store
from handeye_core.params import GAIN_NAMES
from handeye_core.tune import DEFAULT_GAINS


def test_gain_names_become_keys_and_bad_names_are_refused() -> None:
    assert tune_keys("all", tie=True) == DEFAULT_GAINS
    assert tune_keys("k0, j_hat", tie=False) == ("controller.x.k0", "controller.x.j_hat",
                                                  "controller.y.k0", "controller.y.j_hat")
    with pytest.raises(store.PresetError) as exc:
        tune_keys("k0, kp", tie=True)
    assert "'kp'" in exc.value.problems[0] and "Gains" in exc.value.problems[0]
    assert len(tune_keys("", tie=False)) == 2 * len(GAIN_NAMES)


def test_tune_runs_applies_through_the_editor_and_saves_provenance(
        dash: Dashboard, client: RecordingClient, tmp_path) -> None:
    t = dash.tune
    # A preset that catches up in 0.5 s, on short runs: a quick test that can still improve.
    dash.editor.replace(store.load_builtin("experiment-gains-circle"), "experiment-gains-circle")
    assert dash.editor.change({"metrics.settle_s": 1.0}) == []
    base = dash.editor.preset
    t.gains.value = "k0, j_hat"
    t.budget.value = 20.0  # a few generations of 8 sets (the child process starts in ~1 s)
    t.seeds.value = 1
    t.run_length.value = 3.0
    press(t.tune_button, client)
    wait_for(lambda: t.result is not None, what="the tuning run")
    r = t.result
    assert r.cost_after <= r.cost_before and r.evaluations >= 9  # the base and 8 sets at least
    assert f"{r.cost_after:.4g}" in t.status.content
    if r.cost_after == r.cost_before:  # nothing better found in the budget (a loaded machine)
        assert t.apply_button.disabled
        pytest.skip("the search found nothing better within its budget on this machine's load")
    assert not t.apply_button.disabled
    assert dash.editor.preset == base  # nothing applied before Apply
    press(t.apply_button, client)
    p = dash.editor.preset
    k0, jh = r.values["controller.*.k0"], r.values["controller.*.j_hat"]
    assert p.controller.x.k0 == p.controller.y.k0 == k0
    assert p.controller.x.j_hat == p.controller.y.j_hat == jh
    assert p.meta.tuned is not None and p.meta.tuned.gains == ("controller.*.k0",
                                                               "controller.*.j_hat")
    if (k0, jh) != (base.controller.x.k0, base.controller.x.j_hat):
        assert "differ" in dash.gains.diff.content
    assert dash.presets.request_save("tuned", client) == "saved"
    saved = store.load(tmp_path / "tuned.toml")
    assert saved.meta.tuned == p.meta.tuned and saved.controller.x.k0 == k0


def test_apply_goes_through_validation(dash: Dashboard, client: RecordingClient) -> None:
    t = dash.tune
    assert dash.editor.change({"metrics.settle_s": 1.0}) == []
    t.gains.value, t.budget.value, t.seeds.value, t.run_length.value = "k0", 600.0, 1, 3.0
    assert t.start(client)
    press(t.stop_button, client)
    wait_for(lambda: t.result is not None, what="the tuning run")
    t.result = dataclasses.replace(t.result, values={"controller.*.j_hat": 0.0},
                                   cost_after=t.result.cost_before - 1.0)
    before = dash.editor.preset
    assert t.apply(client)
    assert dash.editor.preset == before
    assert "controller.x.j_hat" in client.notes[-1][1]


def test_stop_really_stops_and_bad_input_is_refused(dash: Dashboard,
                                                    client: RecordingClient) -> None:
    t = dash.tune
    t.run_length.value = 5.0  # not past settle_s = 10
    assert not t.start(client)
    assert "Tune run length s" in client.notes[-1][1]
    # Short runs, so the child reaches its first stop check soon even on a loaded machine.
    assert dash.editor.change({"metrics.settle_s": 1.0}) == []
    t.run_length.value, t.budget.value, t.seeds.value = 3.0, 600.0, 1
    assert t.start(client)
    assert not t.start(client)
    assert "already" in client.notes[-1][1]
    # Stop once the search runs in its child process (it reports its progress). The child's
    # start-up (spawn, imports, the kernel from numba's cache) took from 2 s to over 30 s on a
    # loaded 2-core machine: a generous wait for that, then Stop must end it promptly.
    wait_for(lambda: "generation" in t.status.content, timeout_s=180.0,
             what="the search to report from its child process")
    press(t.stop_button, client)
    stopped_at = time.monotonic()
    wait_for(lambda: t.result is not None, timeout_s=60.0, what="the stopped tuning run")
    took = time.monotonic() - stopped_at
    print(f"the search ended {took:.1f} s after Stop")
    assert t.result.stopped and t.result.elapsed_s < 600.0
    assert took < 30.0  # the child checks at every chunk of runs, not at the end of the budget
    assert t.job.wait(5.0)  # its thread ends right after showing the result
    assert "stopped" in t.status.content
    dash.gains.kind.handles[0].value = "ladrc"
    t.result = None
    assert not t.start(client)
    assert "controller.kind" in client.notes[-1][1]


def test_a_budget_that_cannot_finish_one_generation_is_refused_before_starting(
        dash: Dashboard, client: RecordingClient) -> None:
    t = dash.tune
    # 0.02 s: this request's estimate was 0.46 s on a quiet 2-core machine, so 0.5 s was not
    # too little there.
    t.gains.value, t.budget.value, t.seeds.value, t.run_length.value = "all", 0.02, 3, 30.0
    assert not t.start(client)
    title, body = client.notes[-1]
    assert title == "Tune refused" and "cannot finish one generation" in body
    assert "52 parameter sets x 3 seeds x 30 s runs" in body  # 4 x 13 gains, scipy's popsize
    assert not t.job.running and t.result is None


def test_apply_stays_disabled_when_nothing_improved(dash: Dashboard,
                                                    client: RecordingClient) -> None:
    t = dash.tune
    assert dash.editor.change({"metrics.settle_s": 1.0}) == []
    t.gains.value, t.budget.value, t.seeds.value, t.run_length.value = "k0", 600.0, 1, 3.0
    assert t.start(client)
    press(t.stop_button, client)  # stopped at once: the base is all it has seen
    wait_for(lambda: t.result is not None, what="the stopped tuning run")
    same = dataclasses.replace(t.result, cost_after=t.result.cost_before)
    t._on_done(same)
    assert t.apply_button.disabled and "No improvement" in t.status.content
    before = dash.editor.preset
    assert t.apply(client) and dash.editor.preset == before


def test_the_tune_request_carries_the_hard_limits_of_the_command_line(dash: Dashboard) -> None:
    """Max speed 0 takes the preset's robot.speed_limit_mm_s, as tune's default; a typed one and
    the FOV margin are the request's; a margin wider than half the image is refused by name."""
    from handeye_core.tune import hard_limits

    t = dash.tune
    dash.editor.replace(store.load_builtin("paper-simulation"), "paper-simulation")
    assert dash.editor.change({"robot.speed_limit_mm_s": 120.0}) == []
    t.max_speed.value, t.fov_margin.value = 0.0, 10.0
    assert t.request().limits == hard_limits(dash.editor.preset) \
        and t.request().limits.max_speed_mm_s == 120.0
    t.max_speed.value, t.fov_margin.value = 90.0, 25.0
    limits = t.request().limits
    w, h = dash.editor.preset.camera.image_size_px
    assert limits.max_speed_mm_s == 90.0 and limits.fov_half_px == (w / 2 - 25, h / 2 - 25)
    t.fov_margin.value = 1000.0
    with pytest.raises(store.PresetError) as exc:
        t.request()
    assert "FOV margin px" in exc.value.problems[0]


def test_load_of_another_preset_clears_the_tuning_result(dash: Dashboard,
                                                         client: RecordingClient) -> None:
    t = dash.tune
    assert dash.editor.change({"metrics.settle_s": 1.0}) == []
    t.gains.value, t.budget.value, t.seeds.value, t.run_length.value = "k0", 600.0, 1, 3.0
    assert t.start(client)
    press(t.stop_button, client)
    wait_for(lambda: t.result is not None, what="the stopped tuning run")
    t._on_done(dataclasses.replace(t.result, cost_after=t.result.cost_before - 1.0))
    assert not t.apply_button.disabled
    dash.presets.dropdown.value = "square-arm (built-in)"
    assert dash.presets.load_selected(client)
    assert t.result is None and t.apply_button.disabled
    assert "Cleared by Load of **square-arm**" in t.status.content
    assert "paper-simulation" in t.status.content


def test_a_tune_that_ends_after_a_load_is_not_offered(dash: Dashboard,
                                                      client: RecordingClient) -> None:
    t = dash.tune
    assert dash.editor.change({"metrics.settle_s": 1.0}) == []
    t.gains.value, t.budget.value, t.seeds.value, t.run_length.value = "k0", 600.0, 1, 3.0
    assert t.start(client)
    press(t.stop_button, client)
    wait_for(lambda: t.result is not None, what="the stopped tuning run")
    done = dataclasses.replace(t.result, cost_after=t.result.cost_before - 1.0)
    t._show_start(t.request())  # a new tune starts on paper-simulation...
    dash.presets.dropdown.value = "square-arm (built-in)"
    assert dash.presets.load_selected(client)  # ...square-arm is loaded while it runs...
    t._on_done(done)  # ...and it ends
    assert t.result is None and t.apply_button.disabled
    assert "was loaded meanwhile" in t.status.content
