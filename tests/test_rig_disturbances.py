"""The rig's simulated devices run a preset's [[disturbance]] events as the simulation does
(events.py's rules at the loop's time): an input velocity and a plant gain move the simulated
hand (in this process and as the page's SimArm across the shared block), a camera bump moves the
rendered camera, a dropout holds the measurement and an image offset shifts it. Each is checked
against what the event means (an integral of its velocity, a projection by the moved camera, a
constant shift), not against a run of the code under test."""

from __future__ import annotations

import time

import numpy as np
import pytest

from handeye_core.events import camera_of
from handeye_core.presets import load_builtin, preset_from_dict, to_dict
from handeye_core.trace import INDEX

from app.rig import link as L
from app.rig.cameras import SimCamera
from app.rig.robots import SimArm, SimRobot
from app.rig.loop import RigLoop
from helpers import wait_for

RIG = {"camera.frame_period_s": 0.02, "controller.substeps": 20, "rig.speed_limit_mm_s": 300.0}


def _with_events(events: list[dict], **over) -> object:
    data = to_dict(load_builtin("paper-simulation", {**RIG, **over}))
    data["disturbance"] = events
    return preset_from_dict(data, "test")


def test_an_input_velocity_moves_the_sim_hand_by_its_integral_and_a_plant_gain_scales_it():
    """No command, a 40 mm/s step on robot y from 0.5 to 1.0 s: the hand moves 20 mm on y, and
    nothing before 0.5 s; then a plant gain of 0.5 from 2 s: a 50 mm/s command held 1 s moves it
    25 mm (to the hand step, 1 ms x 50 mm/s)."""
    p = _with_events([
        {"kind": "input", "t0_s": 0.5, "t1_s": 1.0, "amplitude_mm_s": [0.0, 40.0, 0.0]},
        {"kind": "plant_gain", "t0_s": 2.0, "factor": 0.5}])
    robot = SimRobot(p)
    w0 = robot.position()
    for _ in range(25):  # 0.5 s in 20 ms ticks
        robot.tick(0.02)
    np.testing.assert_array_equal(robot.position(), w0)
    for _ in range(75):  # to 2 s
        robot.tick(0.02)
    assert robot.position() - w0 == pytest.approx([0.0, 20.0, 0.0], abs=1e-6)
    w1 = robot.position()
    v = np.zeros(3)
    v[robot.axes[0]] = 50.0  # a driven axis
    for _ in range(50):
        robot.speed(v)  # renewed every tick, as the loop does
        robot.tick(0.02)
    k = robot.axes[0]
    assert robot.position()[k] - w1[k] == pytest.approx(25.0, abs=0.05)  # to the lag's first step


def test_the_sim_arm_waits_for_the_loops_start_on_the_shared_block():
    """The page's SimArm (its own thread, the wall clock) runs the events at the loop's time: a
    100 mm/s step on robot x from 0.2 to 0.5 s after the loop's start moves the hand 30 mm, and
    nothing happens before the loop has started."""
    p = _with_events([{"kind": "input", "t0_s": 0.2, "t1_s": 0.5,
                       "amplitude_mm_s": [100.0, 0.0, 0.0]}])
    link = L.Link(L.new_block())
    arm = SimArm(p, link)
    try:
        w0 = link.position().copy()
        time.sleep(0.6)
        np.testing.assert_array_equal(link.position(), w0)  # not started: no event
        link.started(time.monotonic())
        # the arm's thread integrates on the wall clock: wait (a loaded machine may starve it)
        # until a tick past the event's end has run
        wait_for(lambda: arm.sim.run_t0 is not None and arm.sim.t - arm.sim.run_t0 > 0.6,
                 timeout_s=30, what="the sim arm past the event")
        wait_for(lambda: link.position()[0] - w0[0] > 29.0, timeout_s=30, what="the push")
        time.sleep(0.2)  # past the window: no more motion
        moved = link.position() - w0
        assert moved == pytest.approx([30.0, 0.0, 0.0], abs=0.2)  # 30 mm to a few hand steps
    finally:
        arm.close()


def _loop(events: list[dict]):
    p = _with_events(events)
    robot = SimRobot(p)
    return p, robot, RigLoop(p, SimCamera(p, robot), robot)


def _run(loop: RigLoop, p, seconds: float, start: int = 0) -> int:
    n = int(round(seconds / p.frame_dt_s))
    for k in range(start, start + n):
        loop.step(k * p.frame_dt_s)
    return start + n


def test_a_camera_bump_moves_the_rendered_camera_at_its_time():
    """Disarmed (the hand still): before the bump the rendered hand is at the nominal camera's
    projection; from t0 on at the bumped camera's (events.camera_of, 2 deg and 10 mm), and the
    detection follows it."""
    p, robot, loop = _loop([{"kind": "camera_bump", "t0_s": 1.0, "rotation_deg": [0.0, 2.0, 0.0],
                             "translation_mm": [10.0, 0.0, 0.0]}])
    _run(loop, p, 2.0)
    rows = loop.snapshot()
    w = robot.position()
    before, after = rows[rows[:, 0] < 1.0 - 1e-9], rows[rows[:, 0] >= 1.0 - 1e-9]
    want0, want1 = camera_of(p, 0.0).project(w), camera_of(p, 1.0).project(w)
    assert np.linalg.norm(want1 - want0) > 20.0  # the bump is visible
    for part, want in ((before, want0), (after, want1)):
        np.testing.assert_allclose(part[:, [INDEX["p_x"], INDEX["p_y"]]],
                                   np.tile(want, (len(part), 1)), atol=1e-9)
        np.testing.assert_allclose(part[:, [INDEX["pm_x"], INDEX["pm_y"]]],
                                   np.tile(want, (len(part), 1)), atol=0.3)


def test_a_dropout_holds_the_measurement_and_an_image_offset_shifts_it():
    """Armed on the circle: from 2 to 2.5 s the law is given the last measurement (constant while
    the hand moves on); from 3 to 4 s the measurement is the detection shifted by (7, -4) px."""
    p, robot, loop = _loop([
        {"kind": "dropout", "t0_s": 2.0, "t1_s": 2.5},
        {"kind": "image_offset", "t0_s": 3.0, "t1_s": 4.0, "offset_px": [7.0, -4.0]}])
    k = _run(loop, p, 1.0)
    assert loop.arm() == ""
    _run(loop, p, 4.5, k)
    rows = loop.snapshot()
    t = rows[:, 0]
    pm = rows[:, [INDEX["pm_x"], INDEX["pm_y"]]]
    true = rows[:, [INDEX["p_x"], INDEX["p_y"]]]
    held = (t >= 2.0 - 1e-9) & (t < 2.5 - 1e-9)
    assert np.ptp(pm[held], axis=0).max() == 0.0  # the last measurement, held
    assert np.ptp(true[held], axis=0).max() > 1.0  # while the hand moves
    shifted = (t >= 3.0 - 1e-9) & (t < 4.0 - 1e-9)
    np.testing.assert_allclose(pm[shifted] - true[shifted],
                               np.tile([7.0, -4.0], (shifted.sum(), 1)), atol=0.3)
    clean = (t >= 4.0 + 1e-9) | ((t > 1.0) & (t < 2.0 - 1e-9))
    assert np.abs(pm[clean] - true[clean]).max() < 0.3
    assert loop.armed


def test_a_live_change_of_the_events_applies_from_then_on():
    """An input event added while the rig runs (set_preset, as the page's edits) moves the sim
    hand by its integral from its start: 30 mm/s on robot y from 1.0 to 1.5 s, 15 mm."""
    p, robot, loop = _loop([])
    k = _run(loop, p, 0.8)
    w0 = robot.position()
    loop.set_preset(_with_events([{"kind": "input", "t0_s": 1.0, "t1_s": 1.5,
                                   "amplitude_mm_s": [0.0, 30.0, 0.0]}]))
    _run(loop, p, 1.2, k)
    assert robot.position() - w0 == pytest.approx([0.0, 15.0, 0.0], abs=1e-6)
