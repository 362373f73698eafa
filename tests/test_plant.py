"""The hand's motion: axis mapping, the first-order lag, the speed limit, arm kinematics."""

from __future__ import annotations

import math

import numpy as np
import pytest

from handeye_core.params import ArmParams, RobotParams
from handeye_core.plant import Plant

START = np.array([-5.7, -40.8, -2.0])


def _plant(**robot) -> Plant:
    return Plant(RobotParams(**robot), ArmParams(), 0.001, START)


@pytest.mark.parametrize("axis_map,moved", [(("y", "z"), (1, 2)), (("x", "y"), (0, 1)),
                                            (("y", "x"), (1, 0))])
def test_each_controller_drives_its_mapped_axis(axis_map, moved):
    plant = _plant(axis_map=axis_map)
    plant.advance(10.0, -20.0, 100)  # 0.1 s
    delta = np.array(plant.W) - START
    assert delta[moved[0]] == pytest.approx(1.0) and delta[moved[1]] == pytest.approx(-2.0)
    still = ({0, 1, 2} - set(moved)).pop()
    assert delta[still] == 0.0


def test_lag_is_the_exact_first_order_response():
    tau, u, t = 0.3, 50.0, 0.45
    plant = _plant(axis_map=("y", "z"), lag_tau_s=tau)
    plant.advance(u, 0.0, round(t / 0.001))
    assert plant.v[1] == pytest.approx(u * (1 - math.exp(-t / tau)), rel=1e-12)
    # the position is the integral of the sampled velocity: u (t - tau (1 - e^(-t/tau))) to O(dt)
    expected = u * (t - tau * (1 - math.exp(-t / tau)))
    assert plant.W[1] - START[1] == pytest.approx(expected, rel=5e-3)


def test_speed_limit_caps_the_norm_and_keeps_the_direction():
    plant = _plant(speed_limit_mm_s=100.0)
    plant.advance(300.0, 400.0, 1)
    assert math.hypot(plant.v[1], plant.v[2]) == pytest.approx(100.0)
    assert plant.v[2] / plant.v[1] == pytest.approx(400.0 / 300.0)


def test_arm_kinematics_moves_the_hand_like_the_command():
    plant = _plant(kinematics="arm")
    assert plant.q is not None
    np.testing.assert_allclose(plant.W, START, atol=1e-3)  # the IK placed the arm on the start
    plant.advance(20.0, 10.0, 500)  # 0.5 s
    np.testing.assert_allclose(np.array(plant.W) - START, [0.0, 10.0, 5.0], atol=0.2)


def test_switching_to_arm_places_it_on_the_current_hand():
    plant = _plant()
    plant.advance(100.0, 50.0, 200)
    here = list(plant.W)
    plant.set_params(RobotParams(kinematics="arm"), ArmParams(), 0.001)
    np.testing.assert_allclose(plant.W, here, atol=1e-3)
    plant.set_params(RobotParams(), ArmParams(), 0.001)
    assert plant.q is None
