"""The rig's MuJoCo devices (app/rig/devices.py): ``--robot mujoco``, the dynamic UR5 of
handeye_core.mujoco_plant as the rig's robot, and ``--camera mujoco``, MuJoCo's rendering of it.

References: the kinematic arm (robot.kinematics = "arm", the rig's SimRobot through the compiled
kernel) that an ideal servo must follow, the camera model's projection of the hand that the
rendered frame's detection must find, and the rig's safety rules (tests/test_rig.py's): still
until armed, commands clipped and expiring, any doubt a stop."""

from __future__ import annotations

import os
import subprocess
import sys
import time

import numpy as np
import pytest

from handeye_core.presets import load_builtin
from handeye_core.trace import INDEX

pytest.importorskip("mujoco", reason="MuJoCo is not installed (the mujoco extra)")

from app.rig import link as L  # noqa: E402
from app.rig.cameras import MujocoRigCamera, SimCamera  # noqa: E402
from app.rig.devices import check_specs  # noqa: E402
from app.rig.robots import MujocoRobot, SimArm, SimRobot  # noqa: E402
from app.rig.loop import RigLoop  # noqa: E402
from helpers import wait_for  # noqa: E402

RIG = {"camera.frame_period_s": 0.02, "controller.substeps": 20, "rig.speed_limit_mm_s": 300.0}
IDEAL = {"mujoco.servo_bandwidth_hz": 1000.0, "mujoco.servo_delay_s": 0.0}


def _preset(**over):
    return load_builtin("paper-simulation", {**RIG, **over})


def _run(loop: RigLoop, p, frames: int, start: int = 0) -> int:
    for k in range(start, start + frames):
        loop.step(k * p.frame_dt_s)
    return start + frames


def _reasons(loop: RigLoop) -> list[str]:
    return [s.reason for s in loop.stops.all()]


def test_an_ideal_mujoco_robot_follows_the_kinematic_arm():
    """The same command sequence (with an expiry in it) moves the MuJoCo arm with an ideal servo
    as the rig's kinematic arm within 0.2 mm (the servo's few steps to reach each new target)."""
    p = _preset(**IDEAL, **{"robot.kinematics": "arm", "rig.command_expiry_s": 0.1})
    kin, dyn = SimRobot(p), MujocoRobot(p)
    np.testing.assert_allclose(dyn.position(), kin.position(), atol=1e-6)
    np.testing.assert_allclose(dyn.joints(), kin.joints(), atol=1e-12)
    gap, moved = 0.0, 0.0
    for k in range(150):
        if k % 50 < 30:  # commands for 0.6 s, then none for 0.4 s: each expires after 0.1 s
            v = np.array([0.0, 60.0 * np.cos(k / 20), -40.0 * np.sin(k / 15)])
            kin.speed(v)
            dyn.speed(v)
        kin.tick(0.02)
        dyn.tick(0.02)
        gap = max(gap, float(np.abs(dyn.position() - kin.position()).max()))
        moved = max(moved, float(np.abs(kin.position() - SimRobot(p).position()).max()))
    assert moved > 20.0  # the commands moved the hand
    assert gap < 0.2


def test_a_slow_late_mujoco_robot_lags_and_its_command_still_expires():
    """A 5 Hz, 40 ms servo: the hand trails the kinematic arm, and a command not renewed stops
    the hand by itself (the expiry is on the robot's side)."""
    p = _preset(**{"mujoco.servo_bandwidth_hz": 5.0, "mujoco.servo_delay_s": 0.04,
                   "rig.command_expiry_s": 0.2})
    kin, dyn = SimRobot(p.model_copy(update={"robot": p.robot.model_copy(
        update={"kinematics": "arm"})})), MujocoRobot(p)
    w0 = dyn.position()
    v = np.array([0.0, 50.0, 0.0])
    kin.speed(v)
    dyn.speed(v)
    kin.tick(0.1)
    dyn.tick(0.1)
    assert np.linalg.norm(dyn.position() - w0) < 0.5 * np.linalg.norm(kin.position() - w0)
    for _ in range(100):  # 2 s, no new command
        dyn.tick(0.02)
    w1 = dyn.position()
    dyn.tick(0.5)
    assert np.linalg.norm(dyn.position() - w1) < 0.05  # stopped
    assert 0.5 * 50.0 * 0.2 < np.linalg.norm(w1 - w0) < 1.5 * 50.0 * 0.2  # about v x expiry


def test_the_mujoco_robot_stays_still_until_armed_then_catches_the_circle():
    p = _preset()
    robot = MujocoRobot(p)
    loop = RigLoop(p, SimCamera(p, robot), robot)
    start = robot.position()
    k = _run(loop, p, 25)
    assert np.array_equal(robot.position(), start)  # disarmed: never moved
    assert loop.arm() == ""
    _run(loop, p, 1250, k)
    rows = loop.snapshot()
    e = np.hypot(rows[:, INDEX["p_x"]] - rows[:, INDEX["p_ref_x"]],
                 rows[:, INDEX["p_y"]] - rows[:, INDEX["p_ref_y"]])
    assert e[rows[:, 0] > rows[-1, 0] - 5.0].max() < 5.0  # caught and tracked
    u = rows[:, [INDEX["u_x"], INDEX["u_y"]]]
    assert np.linalg.norm(u, axis=1).max() <= 300.0 + 1e-9  # every command clipped
    assert loop.armed and _reasons(loop) == []
    loop.stop("test")
    w = robot.position()
    robot.tick(1.0)
    assert np.linalg.norm(robot.position() - w) < 5.0  # a stop brakes the servos at once


def test_an_unstable_mujoco_robot_is_a_stop_with_zero_speed():
    p = _preset()
    robot = MujocoRobot(p)
    loop = RigLoop(p, SimCamera(p, robot), robot)
    k = _run(loop, p, 5)
    assert loop.arm() == ""
    k = _run(loop, p, 10, k)
    robot.arm.data.qvel[1] = np.nan  # what a blown-up integration leaves
    _run(loop, p, 3, k)
    assert not loop.armed
    assert "unstable" in _reasons(loop)[0]
    assert np.array_equal(robot.command, np.zeros(3))


def test_the_sim_arm_thread_publishes_the_mujoco_arm_and_its_failure():
    """In the rig's processes the MuJoCo arm is the page's SimArm: the loop's side reads its hand
    and joint angles from the shared block, and a non-finite state there is an error on read."""
    p = _preset()
    link = L.Link(L.new_block())
    arm = SimArm(p, link, robot="mujoco")
    try:
        assert isinstance(arm.sim, MujocoRobot)
        np.testing.assert_allclose(link.position(), arm.sim.position())
        np.testing.assert_allclose(link.joints(), arm.sim.joints())
        with arm._lock:
            arm.sim.arm.data.qpos[0] = np.nan
        wait_for(lambda: link.joints() is None, 5.0, "the failure to be published")
        with pytest.raises(RuntimeError, match="unstable"):
            link.position()
    finally:
        arm.close()


def _renderer_or_skip() -> None:
    from handeye_core.mujoco_plant import renderer_problem

    problem = renderer_problem()
    if problem is not None:
        pytest.skip(problem)


def test_the_rendered_camera_sees_the_mujoco_robots_marker_where_the_model_projects_it():
    _renderer_or_skip()
    p = _preset(**{"noise.sigma_px": 0.0})
    robot = MujocoRobot(p)
    cam = MujocoRigCamera(p, robot)
    try:
        loop = RigLoop(p, cam, robot)
        k = _run(loop, p, 3)
        assert loop.arm() == ""
        _run(loop, p, 40, k)
        rows = loop.snapshot()
        assert _reasons(loop) == [] and rows[:, INDEX["lost"]].max() == 0.0
        assert np.ptp(rows[:, INDEX["p_y"]]) > 10.0  # the marker moved in the image
        det = rows[:, [INDEX["pm_x"], INDEX["pm_y"]]] - rows[:, [INDEX["p_x"], INDEX["p_y"]]]
        assert np.abs(det).max() < 0.6  # test_mujoco.RENDER_TOL_PX: the lights' shading
        assert loop.frame.shape == tuple(reversed(p.camera.image_size_px))
    finally:
        cam.close()


def test_a_rendered_camera_needs_joint_angles():
    _renderer_or_skip()
    p = _preset()  # robot.kinematics = "point": no arm to render
    with pytest.raises(ValueError, match="--robot mujoco"):
        check_specs("mujoco", "sim", p)
    with pytest.raises(RuntimeError, match="--robot mujoco"):
        MujocoRigCamera(p, SimRobot(p))
    check_specs("mujoco", "mujoco", p)
    check_specs("mujoco", "sim", _preset(**{"robot.kinematics": "arm"}))


def _rig_cli(env: dict, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "app.cli", "rig", "--port", "0", *args],
                          env=env, capture_output=True, text=True, timeout=120)


def test_rig_with_a_mujoco_camera_and_no_renderer_is_one_line_and_exit_2():
    env = {k: v for k, v in os.environ.items()
           if k not in ("MUJOCO_GL", "DISPLAY", "WAYLAND_DISPLAY", "PYOPENGL_PLATFORM")}
    env["MUJOCO_GL"] = "glfw"  # a window system's GL, and no display to open it on
    out = _rig_cli(env, "--camera", "mujoco", "--robot", "mujoco")
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "--camera mujoco" in lines[0] and "MUJOCO_GL" in lines[0], \
        out.stderr


def test_rig_with_a_mujoco_camera_on_a_point_hand_is_one_line_and_exit_2():
    _renderer_or_skip()
    out = _rig_cli(dict(os.environ), "--camera", "mujoco", "--robot", "sim")
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "joint angles" in lines[0], out.stderr


def test_the_rig_process_runs_the_mujoco_arm_in_the_page_process_and_stops_it():
    """RigProcess with --robot mujoco: the loop's process drives the page's MuJoCo arm through
    the shared block; it is still until armed, moves when armed and a stop is zero speed."""
    from app.rig.proc import RigProcess

    p = _preset(**{"camera.frame_period_s": 0.04, "controller.substeps": 40,
                   "rig.deadline_margin_s": 1.0})
    rig = RigProcess(p, "sim", "mujoco")
    try:
        rig.start(timeout_s=240.0)
        assert isinstance(rig.sim_arm.sim, MujocoRobot)
        w = rig.sim_arm.sim.position()
        time.sleep(0.3)
        assert np.array_equal(rig.sim_arm.sim.position(), w)  # disarmed
        why = ["not tried"]

        def arm() -> bool:
            why[0] = rig.arm()
            return not why[0]

        wait_for(arm, 30.0, f"Arm to be accepted (last refusal: {why[0]})")
        wait_for(lambda: np.linalg.norm(rig.sim_arm.sim.position() - w) > 5.0, 20.0,
                 "the arm to move")
        rig.stop("test")
        assert np.array_equal(rig.sim_arm.sim.command, np.zeros(3))
    finally:
        rig.close()


def test_the_rig_process_renders_the_page_process_arm_with_a_mujoco_camera():
    """--camera mujoco --robot mujoco in the rig's processes: the loop's process renders the arm
    at the joint angles the page's MuJoCo arm publishes, finds the marker there, and drives it."""
    _renderer_or_skip()
    from app.rig.proc import RigProcess

    # rendering in software takes about 0.1-0.3 s a frame here: a slow camera, a wide margin
    p = _preset(**{"camera.frame_period_s": 0.2, "controller.substeps": 200,
                   "rig.deadline_margin_s": 2.0, "rig.command_expiry_s": 2.0,
                   "noise.sigma_px": 0.0})
    rig = RigProcess(p, "mujoco", "mujoco")
    try:
        rig.start(timeout_s=240.0)
        wait_for(lambda: rig.detection is not None and rig.detection.found, 60.0,
                 "a detection in a rendered frame")
        assert rig.frame.shape == tuple(reversed(p.camera.image_size_px))
        rows = rig.snapshot()
        det = rows[:, [INDEX["pm_x"], INDEX["pm_y"]]] - rows[:, [INDEX["p_x"], INDEX["p_y"]]]
        assert np.nanmax(np.abs(det)) < 0.6  # the rendered marker where the hand projects
        w = rig.sim_arm.sim.position()
        why = ["not tried"]

        def arm() -> bool:
            why[0] = rig.arm()
            return not why[0]

        wait_for(arm, 60.0, f"Arm to be accepted (last refusal: {why[0]})")
        wait_for(lambda: np.linalg.norm(rig.sim_arm.sim.position() - w) > 5.0, 60.0,
                 "the arm to move")
    finally:
        rig.close()
