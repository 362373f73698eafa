"""The sweep heat map panel (app.gui.panels.sweep) through its GUI handles, against handeye_core.sweep."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from app.gui.dashboard import Dashboard
from app.gui.panels.sweep import default_range, sweep_keys
from app.gui.widgets import heatmap
from helpers import RecordingClient, press, wait_for
from handeye_core.params import AxisGains, field_info
from handeye_core.sweep import parse_grid, seeds_for, sweep, with_values


def setup_small(dash: Dashboard, n: int = 3, length: float = 2.0) -> None:
    s = dash.sweep
    s.key1.value = "controller.*.k0"
    s.key2.value = "controller.x.r"
    s.points.value = n
    s.run_length.value = length
    s.metric.value = "effort RMS mm/s (worse axis)"


def test_key_ranges_default_to_the_models_ui_ranges(dash: Dashboard) -> None:
    keys = sweep_keys()
    assert "controller.*.k0" in keys and "controller.y.j_hat" in keys
    assert "noise.sigma_px" in keys
    s = dash.sweep
    s.key1.value = "controller.*.b2"
    ui = field_info(AxisGains, "b2")["ui"]
    assert (s.start1.value, s.stop1.value) == pytest.approx((ui["min"], ui["max"]))
    assert s.log1.value is True
    s.key2.value = "controller.y.alpha"
    ui = field_info(AxisGains, "alpha")["ui"]
    assert (s.start2.value, s.stop2.value, s.log2.value) == (ui["min"], ui["max"], False)
    assert default_range("controller.x.j_hat")[2] is False
    s.key2.value = "none"
    assert not s.start2.visible


def test_heat_map_equals_the_core_sweep_and_apply_best_goes_through_the_editor(
        dash: Dashboard, client: RecordingClient) -> None:
    setup_small(dash)
    s = dash.sweep
    press(s.run_button, client)
    wait_for(lambda: s.outcome is not None, what="the sweep")
    out = s.outcome
    assert out.grid.shape == (3, 3)
    # Independent: the core sweep on the same grid of the same base.
    base = with_values(dash.editor.preset, {"scenario.duration_s": 2.0})
    lo1, hi1, _ = default_range("controller.*.k0")
    lo2, hi2, _ = default_range("controller.x.r")
    ref = sweep(base, [parse_grid(f"controller.*.k0=log:{lo1}:{hi1}:3"),
                       parse_grid(f"controller.x.r=log:{lo2}:{hi2}:3")], seeds_for(base, 1))
    want = np.maximum(ref.grid("effort_rms_mm_s_x"), ref.grid("effort_rms_mm_s_y"))
    np.testing.assert_allclose(out.grid, want, rtol=1e-12, equal_nan=True)
    h, w = s.image.image.shape[:2]
    assert s.image.visible and w > h  # the map with its ticks, and the colour bar at its right
    i, j = np.unravel_index(np.nanargmin(want), want.shape)
    assert out.best == {"controller.*.k0": ref.axes[0].values[i],
                        "controller.x.r": ref.axes[1].values[j]}
    assert f"{out.best_value:.4g}" in s.status.content
    # Every cell can be read; the best is the one shown first.
    assert len(s.cell.options) == 9 and s.cell.value.endswith(f"→ {out.best_value:.4g}")
    for a in ref.axes:  # one axis label per cell
        assert all(f"{k}: {v:.3g}" in s.axes_text.content for k, v in enumerate(a.values, 1))
    assert ("edge of the grid" in s.axes_text.content) == (i in (0, 2) or j in (0, 2))
    assert not s.apply_button.disabled
    press(s.apply_button, client)
    p = dash.editor.preset
    assert p.controller.x.k0 == p.controller.y.k0 == out.best["controller.*.k0"]
    assert p.controller.x.r == out.best["controller.x.r"] and p.controller.y.r == 30.0
    dash.runner.tick(0.0)
    assert dash.runner.sim.preset == p
    # A best point the model refuses changes nothing and names the field.
    s.outcome = dataclasses.replace(out, best={"controller.*.j_hat": 0.0})
    before = dash.editor.preset
    assert s.apply_best(client)
    assert dash.editor.preset == before
    assert "controller.x.j_hat" in client.notes[-1][1]


def test_stop_really_stops_and_bad_ranges_are_refused(dash: Dashboard,
                                                      client: RecordingClient) -> None:
    s = dash.sweep
    s.key1.value = "controller.*.k0"
    s.start1.value = 0.0  # log spacing needs a start > 0
    assert not s.start(client)
    assert "controller.*.k0" in client.notes[-1][1] and s.outcome is None
    s.start1.value = default_range("controller.*.k0")[0]
    setup_small(dash, n=16, length=60.0)  # 256 runs of 60 s: far longer than this test
    assert s.start(client)
    assert not s.start(client)  # one sweep at a time
    assert "already running" in client.notes[-1][1]
    s.job.stop()
    wait_for(lambda: s.outcome is not None, what="the stopped sweep")
    assert s.outcome.result.stopped
    assert "stopped" in s.status.content
    assert not s.run_button.disabled and s.stop_button.disabled


def test_sweeping_gains_needs_the_adrc_controller(dash: Dashboard, client: RecordingClient) -> None:
    dash.gains.kind.handles[0].value = "ibvs"
    setup_small(dash)
    assert not dash.sweep.start(client)
    assert "controller.kind" in client.notes[-1][1]


def test_an_error_in_the_sweep_is_shown_not_swallowed(dash: Dashboard, client: RecordingClient,
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    import app.gui.panels.sweep as gs

    def boom(*_a, **_k):
        raise RuntimeError("batch engine broke")

    monkeypatch.setattr(gs, "sweep", boom)
    setup_small(dash)
    assert dash.sweep.start(client)
    wait_for(lambda: not dash.sweep.job.running, what="the failed job")
    assert "batch engine broke" in dash.sweep.status.content
    assert not dash.sweep.run_button.disabled


def test_a_1d_sweep_on_key_1_is_drawn_as_rows(dash: Dashboard, client: RecordingClient) -> None:
    setup_small(dash, n=4)
    s = dash.sweep
    s.key2.value = "none"
    press(s.run_button, client)
    wait_for(lambda: s.outcome is not None, what="the sweep")
    img, g = s.image.image, s.outcome.grid
    # one column of 4 square cells: the first cell's colour block is as tall as four cells
    # stacked only if every cell shares it, so look at the column under the first cell instead
    first = tuple(heatmap.colour_map(heatmap.auto_scale(g).to_unit(g[:1]))[0])
    same = np.all(img == first, axis=2)
    ys, xs = np.nonzero(same)
    x0 = xs.min()  # the map lies left of its colour bar (which holds every colour too)
    y0 = ys[xs == x0].min()
    cell = int(np.argmin(same[y0, x0:])) or same.shape[1] - x0  # the first cell's width
    x, y = x0 + cell // 4, y0 + cell // 4  # off the outline and the cross-hair
    below = [tuple(img[y + k * cell, x]) for k in range(4)]
    want = [tuple(c) for c in heatmap.colour_map(heatmap.auto_scale(g).to_unit(g))]
    assert below == want and tuple(img[y, x + cell + 1]) != want[0]  # nothing right of it
    assert "rows ↓" in s.axes_text.content and "columns" not in s.axes_text.content


def test_a_run_no_longer_than_the_settle_time_is_refused_for_steady_metrics(
        dash: Dashboard, client: RecordingClient) -> None:
    setup_small(dash, length=10.0)  # metrics.settle_s = 10 s: no steady window at all
    s = dash.sweep
    s.metric.value = "steady RMS px (worse axis)"
    assert not s.start(client)
    assert "metrics.settle_s = 10 s" in client.notes[-1][1] and not s.job.running
    s.metric.value = "catch-up s"  # needs no steady window
    assert s.start(client)
    s.job.stop()
    s.job.wait(30.0)


def test_log_spacing_boxes_show_the_values_used(dash: Dashboard) -> None:
    s = dash.sweep
    s.key1.value = "controller.*.delta0"
    lo, hi, log = default_range("controller.*.delta0")
    assert log and s.log1.value and s.start1.value == lo and s.start1.precision >= 3
    spec = parse_grid(f"controller.*.delta0=log:{s.start1.value}:{s.stop1.value}:3")
    assert spec.values[0] == pytest.approx(lo) and f"{lo:g}" == f"{round(lo, s.start1.precision):g}"


def test_load_of_another_preset_clears_the_sweep_it_no_longer_belongs_to(
        dash: Dashboard, client: RecordingClient) -> None:
    setup_small(dash, n=2)
    s = dash.sweep
    press(s.run_button, client)
    wait_for(lambda: s.outcome is not None, what="the sweep")
    assert s.image.visible and not s.apply_button.disabled
    dash.presets.dropdown.value = "square-arm (built-in)"
    assert dash.presets.load_selected(client)
    assert s.outcome is None and not s.image.visible and s.apply_button.disabled
    assert "Cleared by Load of **square-arm**" in s.status.content
    assert "paper-simulation" in s.status.content
    assert s.apply_best(client) != []  # nothing left to apply


def test_the_colour_scale_is_fixed_for_px_by_default_and_its_control_redraws(
        dash: Dashboard, client: RecordingClient) -> None:
    """A px metric is drawn on the fixed log scale 0.3..30 px (a colour means the same px in
    every sweep); "Map colour top" and "Map colours" redraw the map on screen, not re-run it."""
    from app.gui.panels.sweep import DEFAULT_COLOUR_TOP_PX, FIXED, OWN_RANGE

    setup_small(dash, length=12.0)
    s = dash.sweep
    s.metric.value = "steady RMS px (worse axis)"
    assert s.colours.value == FIXED and s.colour_top.value == DEFAULT_COLOUR_TOP_PX
    assert s.colour_top.visible
    press(s.run_button, client)
    wait_for(lambda: s.outcome is not None, timeout_s=120, what="the sweep")
    out, g = s.outcome, s.outcome.grid
    assert "colour (fixed): 0.3 (dark) → 30 (yellow and above), log scale" in s.axes_text.content

    def colours_of(scale: heatmap.Scale) -> set[tuple[int, ...]]:
        finite = g[np.isfinite(g)]
        return {tuple(c) for c in heatmap.colour_map(scale.to_unit(finite))}

    def in_image() -> set[tuple[int, ...]]:
        return {tuple(c) for c in s.image.image.reshape(-1, 3)}

    assert colours_of(heatmap.Scale(0.3, 30.0, log=True)) <= in_image()
    s.colour_top.value = 3.0
    assert s.outcome is out and "0.03 (dark) → 3 (yellow and above)" in s.axes_text.content
    assert colours_of(heatmap.Scale(0.03, 3.0, log=True)) <= in_image()
    s.colours.value = OWN_RANGE
    assert not s.colour_top.visible  # a control of the fixed scale only
    finite = g[np.isfinite(g)]
    assert f"colour (this map's range): {finite.min():.3g} (dark)" in s.axes_text.content
    s.metric.value = "catch-up s"  # another unit: its own range; back to px: the fixed default
    assert s.colours.value == OWN_RANGE
    s.metric.value = "steady RMS px x"
    assert s.colours.value == FIXED and s.colour_top.value == DEFAULT_COLOUR_TOP_PX
    assert s.colour_top.visible
