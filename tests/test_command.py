"""The loop's command limits (handeye_core/command.py) and the anti-windup they feed the laws."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from handeye_core import presets
from handeye_core.batch import run_batch
from handeye_core.command import clip_code, face_room, fed, frame_limits, limit, unlimited
from handeye_core.controller import Controller, ControllerError
from handeye_core.sim import Simulation
from handeye_core.trace import INDEX

finite = st.floats(-1e4, 1e4, allow_nan=False)
positive = st.floats(1e-3, 1e4, allow_nan=False)


@settings(deadline=None)  # the first example compiles limit()
@given(finite, finite, positive)
def test_the_speed_limit_keeps_the_direction_and_cuts_the_norm(ux, uy, speed):
    lim = (speed, -math.inf, math.inf, -math.inf, math.inf, 1.0)
    ax, ay = limit(lim, ux, uy)
    norm = math.hypot(ux, uy)
    if norm <= speed:
        assert (ax, ay) == (ux, uy)  # inside the limit: the command itself, bit for bit
    else:
        assert math.hypot(ax, ay) == pytest.approx(speed, rel=1e-12)
        assert ux * ay - uy * ax == pytest.approx(0.0, abs=1e-9 * norm * speed)  # parallel
        assert ax * ux >= 0.0 and ay * uy >= 0.0


@settings(deadline=None)
@given(finite, finite, st.floats(-500, 500), st.floats(-500, 500), st.floats(1e-3, 0.1))
def test_a_face_stops_the_hand_on_it_within_the_frame(u, w, lo, span, fdt):
    """Integrated over the frame, the bounded command never carries a hand inside [lo, hi] past
    either face, and it is cut only when it would."""
    hi = lo + abs(span) + 1e-3
    w = min(max(w, lo), hi)
    room_lo, room_hi = face_room(lo, hi, w, fdt)
    lim = (math.inf, room_lo, room_hi, -math.inf, math.inf, 1.0)
    a, _ = limit(lim, u, 0.0)
    ahead = w + a * fdt
    assert lo - 1e-9 * (1 + abs(lo)) <= ahead <= hi + 1e-9 * (1 + abs(hi))
    tol = 1e-9 * (1 + abs(lo) + abs(hi))
    if lo + tol < w + u * fdt < hi - tol:  # clear of both faces (rounding aside): not cut
        assert a == u


def test_a_hand_outside_the_box_may_only_move_back_in():
    lo, hi = face_room(-100.0, 100.0, 120.0, 0.04)  # 20 mm past the upper face
    assert (lo, hi) == (-220.0 / 0.04, 0.0)
    lim = (math.inf, lo, hi, -math.inf, math.inf, 1.0)
    assert limit(lim, 50.0, 0.0) == (0.0, 0.0)
    assert limit(lim, -50.0, 0.0) == (-50.0, 0.0)


def test_frame_limits_bound_the_driven_axes_of_the_box():
    box = np.array([-10.0, -20.0, -30.0, 10.0, 20.0, 30.0])
    speed, lox, hix, loy, hiy, feed = frame_limits(7.0, box, 1, 2, 0.0, 5.0, -30.0, 0.5, 1.0)
    assert (speed, feed) == (7.0, 1.0)
    assert (lox, hix) == (-25.0 / 0.5, 15.0 / 0.5)  # robot y at 5 mm in [-20, 20]
    assert (loy, hiy) == (0.0, 60.0 / 0.5)  # robot z on its lower face


def test_nan_passes_unchanged_and_unlimited_changes_nothing():
    ax, ay = limit((100.0, -1.0, 1.0, -1.0, 1.0, 1.0), math.nan, 0.5)
    assert math.isnan(ax) and ay == 0.5
    assert limit(unlimited(), 1e300, -1e300) == (1e300, -1e300)
    assert clip_code(unlimited(), 1e300, -1e300) == 0
    assert clip_code((1.0, -0.5, 0.5, -math.inf, math.inf, 1.0), 3.0, 0.0) == 1 | 2



@given(st.floats(-1e3, 1e3), st.floats(-1e3, 1e3), st.floats(0.1, 500.0))
@settings(max_examples=50, deadline=None)
def test_a_law_keeps_the_applied_command_under_the_feed_flag_and_its_own_without(ux, uy, speed):
    lim = (speed, -40.0, 60.0, -math.inf, math.inf, 1.0)
    assert fed(lim, ux, uy) == limit(lim, ux, uy)
    assert fed((*lim[:5], 0.0), ux, uy) == (ux, uy)  # the paper's loop: the law's own command


def _steady(name: str, overrides: dict) -> tuple[float, float]:
    rms = Simulation(presets.load_builtin(name, overrides=overrides)).run().metrics.steady_rms_px
    return rms


@pytest.mark.parametrize("name", ["paper-simulation", "square-arm"])
@pytest.mark.parametrize("speed", [100.0, 150.0])
def test_the_anti_windup_keeps_the_steady_error_of_the_unlimited_run(name, speed):
    """The goal: under a 100 or 150 mm/s limit the steady RMS stays within 2x the
    unlimited run's, on both axes, where the law fed its own command (the paper's loop) does not
    hold it at 100 mm/s (paper-simulation: 13.7 px on y against 1.2 px)."""
    free = _steady(name, {"robot.speed_limit_mm_s": 0.0})
    fed = _steady(name, {"robot.speed_limit_mm_s": speed})
    assert all(f <= 2.0 * r for f, r in zip(fed, free)), (fed, free)
    if speed == 100.0:
        own = _steady(name, {"robot.speed_limit_mm_s": speed, "controller.feed_applied": False})
        assert max(o / r for o, r in zip(own, free)) > 2.0, (own, free)


def test_the_applied_command_respects_the_limit_and_the_law_was_fed_it():
    """In a limited run every row's command is within the limit; the law's own command went
    past it (command_peak_mm_s) and the frames cut are counted."""
    p = presets.load_builtin("paper-simulation", overrides={"robot.speed_limit_mm_s": 100.0,
                                                             "scenario.duration_s": 12.0})
    res = Simulation(p).run()
    u = np.hypot(res.trace["u_x"], res.trace["u_y"])
    assert u.max() <= 100.0 * (1 + 1e-12)
    assert res.metrics.command_peak_mm_s > 100.0
    assert res.metrics.clipped_frames == int(np.sum(u > 100.0 * (1 - 1e-9)))
    free = Simulation(presets.load_builtin("paper-simulation")).run().metrics
    assert free.clipped_frames == 0
    assert free.command_peak_mm_s == pytest.approx(float(np.max(np.hypot(
        Simulation(presets.load_builtin("paper-simulation")).run().trace["u_x"],
        Simulation(presets.load_builtin("paper-simulation")).run().trace["u_y"]))), rel=1e-15)


@pytest.mark.parametrize("kind", ["adrc", "ladrc"])
def test_the_u_the_observer_integrates_is_the_applied_command(kind):
    """After a clipped frame the law's u slots hold the command the hand got (the row's u)."""
    ctl = Controller.from_preset("paper-simulation", overrides={"controller.kind": kind,
                                                                "robot.speed_limit_mm_s": 5.0})
    ctl.reset((0.0, 0.0))
    ux, uy = ctl.step((0.0, 0.0), (100.0, -80.0))
    assert math.hypot(ux, uy) == pytest.approx(5.0, rel=1e-12)
    assert (ctl.state["u_x"], ctl.state["u_y"]) == (ux, uy)
    own = Controller.from_preset("paper-simulation", overrides={
        "controller.kind": kind, "robot.speed_limit_mm_s": 5.0, "controller.feed_applied": False})
    own.reset((0.0, 0.0))
    vx, vy = own.step((0.0, 0.0), (100.0, -80.0))
    assert math.hypot(vx, vy) > 5.0  # without the anti-windup the law's command goes out as it is
    assert (own.state["u_x"], own.state["u_y"]) == (vx, vy)


def test_controller_set_limits_and_applied():
    ctl = Controller.from_preset("paper-simulation")
    ctl.reset((0.0, 0.0))
    ctl.set_limits(bounds_mm_s=(-1.0, 0.0, -2.0, 2.0))
    ux, uy = ctl.step((0.0, 0.0), (100.0, -80.0))
    assert 0.0 >= ux >= -1.0 and -2.0 <= uy <= 2.0
    ctl.applied((0.25, -0.5))
    assert (ctl.state["u_x"], ctl.state["u_y"]) == (0.25, -0.5)
    for bad in [{"speed_mm_s": 0.0}, {"speed_mm_s": math.nan}, {"bounds_mm_s": (1.0, 2.0, -1, 1)},
                {"bounds_mm_s": (0.0, 1.0, math.nan, 1.0)}, {"bounds_mm_s": "abcd"}]:
        with pytest.raises(ControllerError):
            ctl.set_limits(**bad)
    with pytest.raises(ControllerError):
        ctl.applied((math.inf, 0.0))


def test_a_batch_equals_its_members_run_alone_under_limits():
    """The limits are per member: a batch of limited and unlimited runs gives each its own
    metrics, as run alone."""
    base = presets.load_builtin("paper-simulation", overrides={"scenario.duration_s": 12.0})
    ps = [base.model_copy(update={"robot": base.robot.model_copy(
        update={"speed_limit_mm_s": v})}) for v in (0.0, 100.0, 250.0)]
    together = run_batch(ps).metrics
    for p, m in zip(ps, together):
        assert Simulation(p).run().metrics == m
    assert together[1].clipped_frames > 0 and together[0].clipped_frames == 0


def test_rows_record_the_applied_command():
    p = presets.load_builtin("paper-simulation", overrides={"robot.speed_limit_mm_s": 100.0,
                                                             "scenario.duration_s": 3.0})
    rows = Simulation(p).run().trace.data
    w = rows[:, [INDEX["w_y"], INDEX["w_z"]]]  # axis_map (y, z), no lag: dW = u dt
    du = np.diff(w, axis=0) / p.frame_dt_s
    np.testing.assert_allclose(du, rows[:-1, [INDEX["u_x"], INDEX["u_y"]]], rtol=1e-6,
                               atol=1e-6)
