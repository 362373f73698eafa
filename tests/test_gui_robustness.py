"""The live Robustness view (app.gui.panels.robustness) and "Tune over poses" through their GUI
handles: a change recomputes the map (equal to the study of that preset, computed apart), a burst
computes only its last change, off computes nothing, a bad grid is refused with nothing started."""

from __future__ import annotations

import numpy as np
import pytest

from app.gui.dashboard import Dashboard
from handeye_core import presets as store
from handeye_core.robust import RobustResult
from handeye_core.study import StudyPreset, StudySpec, run_study
from helpers import RecordingClient, press, wait_for

GRID = "-30:30:3"


@pytest.fixture(scope="module")
def live(tmp_path_factory):
    """One dashboard with the live map on, for the module (one worker process), on its own
    server."""
    import viser

    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    tmp_path = tmp_path_factory.mktemp("live")
    base = store.load_builtin("paper-simulation")
    d = Dashboard(server, base, "paper-simulation", tmp_path, live_robustness=True)
    r = d.robustness
    r.steady.value = 1.0  # runs of settle_s + 1 s: quick maps
    r.yaw.value = r.pitch.value = GRID
    d.start()
    yield d
    d.stop()
    server.stop()


def _study(preset, length: float) -> np.ndarray:
    g = tuple(float(v) for v in (-30, 0, 30))
    result, _ = run_study(StudySpec([StudyPreset("p", preset)], g, g, None, 1, length))
    return result.maps()[0].rms[0]


def _up_to_date(d: Dashboard) -> bool:
    r = d.robustness
    return r.map.up_to_date and r.result is not None and "up to date" in r.state.content


def test_a_gain_change_recomputes_the_map_of_that_preset(live: Dashboard) -> None:
    r = live.robustness
    wait_for(lambda: _up_to_date(live), timeout_s=120, what="the first map")
    first = r.result
    assert live.editor.change({"controller.x.k0": 90.0, "controller.y.k0": 90.0}) == []
    assert "updating" in r.state.content
    wait_for(lambda: _up_to_date(live) and r.result.id > first.id, timeout_s=60,
             what="the map of the change")
    length = live.editor.preset.metrics.settle_s + 1.0
    np.testing.assert_array_equal(r.result.rms, _study(live.editor.preset, length))
    assert "worst" in r.state.content and "median" in r.state.content
    assert r.image.visible


def test_an_unchanged_request_shows_the_map_on_screen_at_once(live: Dashboard) -> None:
    """Asking again for the map already shown (an echo, a Load of the same preset) computes
    nothing and says it is up to date, with the map."""
    r = live.robustness
    r.request()
    wait_for(lambda: _up_to_date(live), timeout_s=120, what="the map")
    shown = r.result
    assert r.request() == shown.id
    assert "up to date" in r.state.content and r.result is shown and r.image.visible
    r._on_load("paper-simulation")  # a Load hides the map of the preset before it
    assert "updating" in r.state.content and not r.image.visible
    assert r.request() == shown.id
    assert "up to date" in r.state.content and r.result is shown and r.image.visible


def test_a_burst_of_changes_computes_only_the_last(live: Dashboard) -> None:
    r = live.robustness
    wait_for(lambda: _up_to_date(live), timeout_s=120, what="the first map")
    shown, done = r.map.counts.shown, r.map.counts.done
    for k0 in (61.0, 62.0, 63.0, 64.0, 65.0):  # faster than the debounce
        assert live.editor.change({"controller.x.k0": k0}) == []
    last = r.map.latest_id
    wait_for(lambda: _up_to_date(live) and r.result.id == last, timeout_s=60,
             what="the map of the last change")
    assert r.map.counts.shown == shown + 1 and r.map.counts.done == done + 1
    assert live.editor.preset.controller.x.k0 == 65.0


def test_off_computes_nothing_and_a_bad_grid_is_refused(live: Dashboard) -> None:
    r = live.robustness
    client = RecordingClient(live.server.gui)
    wait_for(lambda: _up_to_date(live), timeout_s=120, what="the first map")
    r.enabled.value = False
    sent = r.map.counts.sent
    assert live.editor.change({"controller.x.k0": 70.0}) == []
    assert r.request() is None and r.map.counts.sent == sent and "off" in r.state.content
    r.enabled.value = True
    wait_for(lambda: _up_to_date(live), timeout_s=60, what="the map after on")
    sent = r.map.counts.sent
    for field, text in ((r.yaw, "-40:40:0"), (r.pitch, "x"), (r.yaw, "-40:40:401")):
        with live.editor.syncing():
            field.value = text  # the server sets it (no callback), then the tab's edit:
        r._control_changed(client)
        assert "Robustness map refused" in client.notes[-1][0]
        assert "not computed" in r.state.content
        field.value = GRID
    with live.editor.syncing():
        r.steady.value = 5000.0  # 9 runs of 5010 s: 4.5e7 steps, over the live map's bound
    r._control_changed(client)
    assert "over the live map's" in client.notes[-1][1] and "not computed" in r.state.content
    r.steady.value = 1.0
    wait_for(lambda: r.map.counts.sent > sent, timeout_s=10, what="the map of the good grid")
    assert "Map yaw deg" in client.notes[-4][1] and "Map pitch deg" in client.notes[-3][1]
    assert "runs per parameter set exceeds" in client.notes[-2][1]


def test_tune_over_poses_refuses_bad_input_and_runs_with_stop_and_apply(
        dash: Dashboard, client: RecordingClient) -> None:
    t = dash.tune
    dash.editor.replace(store.load_builtin("experiment-gains-circle"), "experiment-gains-circle")
    assert dash.editor.change({"metrics.settle_s": 1.0}) == []
    t.gains.value, t.seeds.value, t.run_length.value, t.budget.value = "k0", 1, 2.5, 12.0
    dash.robustness.yaw.value, dash.robustness.pitch.value = "-20:20:2", "0:0:1"
    for agg, words in (("cvar:1", "Aggregate over poses cvar:1: BETA"),
                       ("best", "unknown aggregate")):
        t.over_poses.aggregate.value = agg
        press(t.over_poses.button, client)
        assert client.notes[-1][0] == "Tune over poses refused" and words in client.notes[-1][1]
        assert not t.job.running
    t.over_poses.aggregate.value = "worst"
    dash.robustness.yaw.value = "-20:20:0"
    press(t.over_poses.button, client)
    assert "Map yaw deg" in client.notes[-1][1] and not t.job.running
    dash.robustness.yaw.value = "-20:20:2"
    press(t.over_poses.button, client)
    assert t.job.running and t.over_poses.button.disabled
    wait_for(lambda: t.result is not None or not t.job.running, timeout_s=120,
             what="the robust tune")
    assert not t.job.error, t.job.error
    r = t.result
    assert isinstance(r, RobustResult) and not t.over_poses.button.disabled
    assert "Over 2 poses" in t.status.content
    if r.cost_after < r.cost_before:
        press(t.apply_button, client)
        assert dash.editor.preset.meta.tuned.robust.poses == 2


def _fake_map(rms: np.ndarray, rid: int):
    from app.runtime.robust_map import MapResult

    n = rms.shape[0]
    axis = tuple(float(v) for v in np.linspace(-30, 30, n))
    summary = {"worst_steady_rms_px": float(np.nanmax(rms)), "median_steady_rms_px": 1.0,
               "best_steady_rms_px": float(np.nanmin(rms)), "diverged": 0, "never_caught": 0,
               "out_of_view": 0, "caught": n * n, "in_view": n * n}
    return MapResult(rid, axis, axis, rms, np.full(rms.shape, "ok"), summary, 0.1)


def _pixels_of(img: np.ndarray, t: float) -> int:
    from app.gui.widgets import heatmap

    return int(np.all(img == heatmap.colour_map(np.array(t)), axis=2).sum())


def test_the_map_keeps_its_colours_between_updates_and_has_a_control(live: Dashboard) -> None:
    """A 3 px pose is drawn at the middle of the default 0.3-30 px log bar (log10(3/0.3) /
    log10(100) = 0.5) whether the other poses err 90 px or 1 px; the colour-top control moves
    it; the table under the map gives every pose's value, the nominal one in bold."""
    r = live.robustness
    r.enabled.value = False  # no live computation in between: only what is drawn here
    r.enabled.value = True
    r.map.cancel()
    before = np.array([[90.0, 93.0, 80.0], [70.0, 3.0, 60.0], [85.0, 50.0, 40.0]])
    after = np.array([[1.0, 1.2, 1.33], [1.1, 3.0, 0.9], [1.3, 1.0, 1.2]])
    r._show(_fake_map(before, 10**6))
    first = r.image.image
    r._show(_fake_map(after, 10**6 + 1))
    second = r.image.image
    cell_px = _pixels_of(first, 0.5)
    assert cell_px > 100 and _pixels_of(second, 0.5) == cell_px  # the same colour, same size
    assert "**3**" in r.table.content and "1.33" in r.table.content
    assert "0.3 (dark) to 30 px" in r.state.content
    r.colour_top.value = 3.0  # 3 px is now the top: yellow
    assert _pixels_of(r.image.image, 0.5) < cell_px // 4
    assert "0.03 (dark) to 3 px" in r.state.content
    r.colour_top.value = 30.0


@pytest.mark.parametrize("text", ["-1e308:1e308:3", "-1e300:1e300:3", "170:190:2"])
def test_a_grid_of_absurd_angles_is_refused_in_the_tab(dash: Dashboard, client: RecordingClient,
                                                       caplog, text: str) -> None:
    """A huge finite yaw is refused in the tab, with no traceback in the log."""
    r, t = dash.robustness, dash.tune
    r.yaw.value = text
    with pytest.raises(store.PresetError) as refused:  # what the live map tells its tab
        r.grid()
    assert len(refused.value.problems) == 1 and "Map yaw deg" in refused.value.problems[0]
    t.gains.value = "k0"
    press(t.over_poses.button, client)
    assert client.notes[-1][0] == "Tune over poses refused" and "Map yaw deg" in client.notes[-1][1]
    assert not t.job.running
    assert "Traceback" not in caplog.text
