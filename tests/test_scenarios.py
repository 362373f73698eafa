"""Target trajectories against their defining formulas."""

from __future__ import annotations

import math

import numpy as np
import pytest

from handeye_core.params import ScenarioParams, SquareParams, StepsParams, Waypoint
from handeye_core.scenarios import make_scenario


def test_circle_is_eq14():
    sc = make_scenario(ScenarioParams())
    for t in (0.0, 1.0, 7.5, 31.4):
        assert sc.target(t) == pytest.approx((150 * math.sin(t / 5), 150 * math.cos(t / 5)))
    assert sc.target(0.0) == pytest.approx((0.0, 150.0))  # the paper's start of the target
    ts = np.linspace(0, 60, 101)
    np.testing.assert_allclose(sc.targets(ts), [sc.target(t) for t in ts])


def test_steps_switch_at_their_times_and_become_final():
    sc = make_scenario(ScenarioParams(kind="steps", steps=StepsParams(waypoints=(
        Waypoint(t_s=0, x_px=113, y_px=108), Waypoint(t_s=0.9, x_px=184, y_px=212)))))
    assert sc.target(0.0) == (113, 108)
    assert sc.target(0.8999) == (113, 108)
    assert sc.target(0.9) == (184, 212)
    assert not sc.is_final(0.5) and sc.is_final(0.9)
    np.testing.assert_array_equal(sc.targets(np.array([0.0, 0.95])), [[113, 108], [184, 212]])


def test_square_runs_at_constant_speed_through_its_corners():
    side, speed = 200.0, 40.0
    sc = make_scenario(ScenarioParams(kind="square", square=SquareParams(side_px=side, speed_px_s=speed)))
    ts = np.linspace(0, 4 * side / speed, 4001)
    pts = sc.targets(ts)
    step = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    np.testing.assert_allclose(step, speed * (ts[1] - ts[0]), rtol=1e-6)
    assert np.abs(pts).max() == pytest.approx(side / 2)
    corners = [sc.target(k * side / speed) for k in range(5)]
    np.testing.assert_allclose(corners, [(-100, -100), (100, -100), (100, 100), (-100, 100), (-100, -100)],
                               atol=1e-9)


def test_figure8_is_a_gerono_lemniscate():
    sc = make_scenario(ScenarioParams(kind="figure8"))
    for t in np.linspace(0, 30, 13):
        x, y = sc.target(t)
        # x = A sin(a), y = B sin(2a) => (y / B)^2 = 4 (x / A)^2 (1 - (x / A)^2)
        assert (y / 100) ** 2 == pytest.approx(4 * (x / 150) ** 2 * (1 - (x / 150) ** 2), abs=1e-9)


def test_waypoints_must_start_at_zero_and_be_ordered():
    with pytest.raises(ValueError, match="t_s = 0"):
        StepsParams(waypoints=(Waypoint(t_s=1.0),))
    with pytest.raises(ValueError, match="must not decrease"):
        StepsParams(waypoints=(Waypoint(t_s=0.0), Waypoint(t_s=2.0), Waypoint(t_s=1.0)))


@pytest.mark.parametrize("axis", ["x", "y"])
def test_sine_moves_one_axis_only(axis: str):
    from handeye_core.params import SineParams

    p = SineParams(axis=axis, amplitude_px=7.0, frequency_hz=2.5, centre_px=(3.0, -4.0),
                   phase_rad=0.3)
    sc = make_scenario(ScenarioParams(kind="sine", sine=p))
    t = np.linspace(0.0, 2.0, 41)
    got = sc.targets(t)
    moving, still = (0, 1) if axis == "x" else (1, 0)
    np.testing.assert_allclose(got[:, moving], p.centre_px[moving]
                               + 7.0 * np.sin(2 * np.pi * 2.5 * t + 0.3), atol=1e-12)
    assert np.all(got[:, still] == p.centre_px[still])


def test_the_kernels_step_target_is_the_last_waypoint_started_for_many_waypoints():
    """kernel.target (bisection) against numpy's searchsorted over 15 000 ordered waypoints,
    repeated times included, at times on, between and after them."""
    from handeye_core import kernel as K

    rng = np.random.default_rng(5)
    times = np.concatenate([[0.0], np.sort(rng.integers(0, 6000, 14999) * 0.01)])
    wp = np.column_stack([times, np.arange(15000.0), -np.arange(15000.0)])
    pf, pi = np.zeros(K.N_PF), np.zeros(K.N_PI, dtype=np.int64)
    pi[K.PI_SCEN], pi[K.PI_NWP] = K.SCEN_STEPS, len(wp)
    for t in np.concatenate([rng.uniform(0, 61, 300), times[rng.integers(0, 15000, 100)]]):
        i = int(np.searchsorted(times, t + 1e-12, side="right")) - 1
        assert K.target(pf, pi, wp, t) == (wp[i, 1], wp[i, 2], i == len(wp) - 1)
