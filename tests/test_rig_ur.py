"""``--robot ur:HOST`` through the real ur-rtde client library against a loopback UR controller
(tests/ur_standin.py, written from UR's published RTDE guide and ur-rtde's control script):
connect, arm, track, every stop, a lost or hung controller, commands that expire on the robot
when the client dies, and the connect deadline."""

from __future__ import annotations

import os
import select
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from handeye_core.arm import Arm
from handeye_core.camera import Camera
from handeye_core.params import RigParams
from handeye_core.presets import load_builtin
from handeye_core.trace import INDEX

from app.rig.cameras import SimCamera
from app.rig.devices import open_robot
from app.rig.loop import RigLoop
from app.rig.ur import STALE_S, URRobot
from helpers import ctrl_c_in_the_rig_page, rig_processes_seen
from ur_standin import HOST, PORTS, StandinProcess

pytest.importorskip("rtde_control", reason="ur-rtde is not installed (pip install ur-rtde)")

REPO = Path(__file__).resolve().parents[1]
RIG = {"camera.frame_period_s": 0.02, "controller.substeps": 20, "rig.speed_limit_mm_s": 300.0,
       "rig.deadline_margin_s": 1.0}  # a late frame on a loaded machine is not what is tested
SPEC = f"ur:{HOST}"
# The documented expiry of a command on the robot, rig.command_expiry_s at its default; and what a
# stand-in cycle may lag on a loaded machine (its controller is a Python thread).
EXPIRY_S = RigParams().command_expiry_s
LAG_S = 0.05


def _preset(**overrides):
    return load_builtin("paper-simulation", {**RIG, **overrides})


def _start_pose(p) -> tuple[float, ...]:
    """The preset's start point of the hand as a tool pose in the UR base frame (m, pointing
    down), so the simulated camera sees the stand-in's tool where it sees the simulated hand."""
    cam = Camera.from_params(p.camera)
    arm = Arm.from_params(p.arm)
    w = cam.back_project(p.robot.start_px, p.robot.start_depth_mm)
    base = arm.base_rotation.T @ (np.asarray(w) - arm.base_position_mm) / 1000.0
    return (*base.tolist(), 0.0, np.pi, 0.0)


def _standin(p=None) -> StandinProcess:
    try:
        return StandinProcess(pose=None if p is None else _start_pose(p))
    except OSError as exc:
        pytest.skip(f"the UR stand-in needs {HOST} ports {PORTS}, which ur-rtde fixes: {exc}")


@pytest.fixture
def standin():
    s = _standin(_preset())
    yield s
    s.close()


def _reasons(loop: RigLoop) -> list[str]:
    return [s.reason for s in loop.stops.all()]


def _until(condition, timeout_s: float) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if condition():
            return True
        time.sleep(0.01)
    return condition()


def _armed_loop(p, robot) -> RigLoop:
    loop = RigLoop(p, SimCamera(p, robot), robot)
    loop.start()
    assert _until(lambda: len(loop.rows) >= 10 and loop.arm() == "", 20.0), _reasons(loop)
    return loop


def test_the_rig_command_on_ur_connects_arms_tracks_and_stops_through_ur_rtde(
        standin, monkeypatch, tmp_path):
    """`handeye-dashboard rig --camera sim --robot ur:127.0.0.1` end to end: the real ur-rtde
    wheel, in the rig's loop process, uploads its control script to the stand-in, the armed
    loop's speedL commands move the stand-in's tool, and Ctrl-C sends speedStop and stopScript."""
    from app.cli.main import main
    loops = rig_processes_seen(monkeypatch)
    ctrl_c = ctrl_c_in_the_rig_page(monkeypatch)
    moved: list[np.ndarray] = []
    rest: list[tuple[np.ndarray, np.ndarray]] = []

    def interrupt():
        try:  # every wait bounded, Ctrl-C always comes; the test's thread asserts
            end = time.monotonic() + 240.0  # a cold cache compiles first
            while (not loops or len(loops[0].rows) < 10) and time.monotonic() < end:
                time.sleep(0.02)
            while loops and loops[0].arm() and time.monotonic() < end:
                time.sleep(0.05)
            start = standin.state()[0]
            rest.append((start, loops[0].snapshot()))  # still at rest: the rows so far
            while time.monotonic() < end:
                pose = standin.state()[0]
                if np.linalg.norm(pose[:3] - start[:3]) > 0.005:  # 5 mm
                    moved.append(pose - start)
                    break
                time.sleep(0.02)
        finally:
            ctrl_c.set()  # what Ctrl-C does, in the page's loop

    threading.Thread(target=interrupt, daemon=True).start()
    args = ["rig", "--preset", "paper-simulation", "--camera", "sim", "--robot", SPEC,
            "--port", "0", "--record-dir", str(tmp_path)]
    for key, value in RIG.items():
        args += ["--set", f"{key}={value}"]
    t0 = standin.t()
    assert main(args) == 0
    loop = loops[0]
    assert moved, f"the stand-in's tool did not move; stops: {_reasons(loop)}"
    assert _reasons(loop)[-1] == "Ctrl-C" and not loop.armed
    scripts = standin.scripts()
    assert len(scripts) == 1 and scripts[0].startswith("def rtde_control():")
    assert len(standin.seen("speedL")) > 10  # a speed command every frame
    assert [t for t in standin.seen("setWatchdog") if t > t0]
    t_stop = standin.seen("speedStop")
    assert t_stop and standin.seen("stopScript")[-1] > t_stop[-1]
    pose, speed, running = standin.state()
    assert not running and np.allclose(speed, 0.0)
    # The loop saw the hand where the controller says the tool is: the base transform applied
    # to the stand-in's own pose, compared while the tool was at rest (before it moved).
    arm = Arm.from_params(load_builtin("paper-simulation", RIG).arm)
    start, rows = rest[0]
    w = arm.base_rotation @ (1000.0 * start[:3]) + arm.base_position_mm
    assert len(rows) and np.allclose(rows[:, [INDEX["w_x"], INDEX["w_y"], INDEX["w_z"]]], w,
                                     atol=0.01)


def test_disarm_a_stop_and_close_each_send_speedStop_and_the_tool_comes_to_rest(standin):
    p = _preset()
    robot = open_robot(SPEC, p)
    loop = _armed_loop(p, robot)
    try:
        for stop in (loop.disarm, lambda: loop.stop("a stop of the loop's watchdog")):
            assert _until(lambda: np.linalg.norm(standin.state()[1][:3]) > 0.002, 10.0)
            before = len(standin.seen("speedStop"))
            stop()
            assert _until(lambda: len(standin.seen("speedStop")) > before, 2.0)
            # disarmed, the loop commands zero speed every frame: the tool stays at rest
            assert _until(lambda: np.allclose(standin.state()[1], 0.0), 2.0)
            assert _until(lambda: loop.arm() == "", 5.0)
        before = len(standin.seen("speedStop"))
    finally:
        loop.close("the test ended")
    assert len(standin.seen("speedStop")) > before and standin.seen("stopScript")
    assert not standin.state()[2]
    assert _reasons(loop)[-1] == "the test ended"


def test_a_dropped_connection_stops_the_rig_saying_why_and_nothing_crashes(standin):
    p = _preset()
    robot = open_robot(SPEC, p)
    loop = _armed_loop(p, robot)
    try:
        assert _until(lambda: np.linalg.norm(standin.state()[1][:3]) > 0.002, 10.0)
        standin.drop()
        assert _until(lambda: not loop.armed, 5.0), _reasons(loop)
        why = _reasons(loop)[-1]
        assert why.startswith("exception in the control loop: RuntimeError: ur:127.0.0.1: ")
        assert "connection" in why or "no new state" in why or "failed" in why
        n = len(_reasons(loop))
        time.sleep(0.3)  # frames pass (not a correctness wait: nothing may happen in it)
        assert loop._thread.is_alive()  # the loop keeps running (disarmed), nothing crashed
        assert len(_reasons(loop)) == n  # the loss is one stop, not one per frame
        loop.arm()  # an attempt to move a lost arm is a stop again, with the same reason
        assert _until(lambda: not loop.armed and len(_reasons(loop)) > n, 5.0)
        assert _reasons(loop)[-1] == why
    finally:
        t = time.monotonic()
        loop.close("the test ended")
    assert time.monotonic() - t < 10.0  # bounded, though the controller is gone


def test_a_hung_controller_is_a_stop_within_the_staleness_bound(standin):
    p = _preset()
    robot = open_robot(SPEC, p)
    loop = _armed_loop(p, robot)
    try:
        assert _until(lambda: np.linalg.norm(standin.state()[1][:3]) > 0.002, 10.0)
        t_mute = time.monotonic()
        standin.mute()
        assert _until(lambda: not loop.armed, 5.0), _reasons(loop)
        assert time.monotonic() - t_mute < STALE_S + 1.5
        assert "no new state from the controller" in _reasons(loop)[-1]
        # the hung controller no longer hears the kicks: its watchdog stops the arm
        assert _until(lambda: not standin.state()[2], 5.0)
        assert standin.seen("watchdog stop")
        assert _until(lambda: np.allclose(standin.state()[1], 0.0), 1.0)
    finally:
        t = time.monotonic()
        loop.close("the test ended")
        assert time.monotonic() - t < 15.0  # every call into ur-rtde bounded


CHILD = """
import sys, time
import numpy as np
from handeye_core.presets import load_builtin
from app.rig.ur import URRobot
p = load_builtin("paper-simulation", {"camera.frame_period_s": 0.02})
ur = URRobot(sys.argv[1], p)
print("connected", flush=True)
while True:
    ur.tick(0.02)
    ur.speed(np.array([0.0, 0.0, 40.0]))
    time.sleep(0.02)
"""


def test_a_killed_client_stops_the_arm_within_the_watchdog_expiry(standin):
    """SIGKILL the process that holds ur-rtde mid-motion: no speedStop can be sent, the socket
    just closes; the control script's watchdog (armed by URRobot) stops the arm."""
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    child = subprocess.Popen([sys.executable, "-c", CHILD, HOST], stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, env=env)
    try:
        ready, _, _ = select.select([child.stdout], [], [], 60.0)
        assert ready, "the child did not connect within 60 s"
        assert child.stdout.readline(), child.stderr.read().decode()[-2000:]
        assert _until(lambda: np.linalg.norm(standin.state()[1][:3]) > 0.02, 10.0)
        t_kill = standin.t()
        child.send_signal(signal.SIGKILL)
        child.wait(timeout=10.0)
        assert _until(lambda: not standin.state()[2], 5.0)
        (t_stop,) = standin.seen("watchdog stop")
        # the last kick came up to a frame (20 ms) before the kill
        assert t_stop - t_kill <= EXPIRY_S + 0.02 + LAG_S
        assert not standin.seen("speedStop")  # nothing was sent: the watchdog did it
        assert _until(lambda: np.allclose(standin.state()[1], 0.0), 1.0)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait(timeout=10.0)


def test_without_kicks_the_arm_stops_within_the_expiry_in_process(standin):
    robot = URRobot(HOST, _preset(**{"rig.deadline_margin_s": 0.05}))
    try:
        robot.tick(0.0)
        robot.speed(np.array([0.0, 30.0, 0.0]))
        assert _until(lambda: np.linalg.norm(standin.state()[1][:3]) > 0.01, 10.0)
        t_last = standin.seen("update input_int_register_0")[-1]  # the last "kick"
        assert _until(lambda: not standin.state()[2], 5.0)
        (t_stop,) = standin.seen("watchdog stop")
        assert EXPIRY_S - 0.01 <= t_stop - t_last <= EXPIRY_S + LAG_S
        with pytest.raises(RuntimeError, match="control script is not running"):
            robot.speed(np.zeros(3))
    finally:
        robot.close()


def _one_line_failure(capfd) -> tuple[str, float]:
    p = _preset()
    t = time.monotonic()
    with pytest.raises(RuntimeError) as info:
        open_robot(SPEC, p)
    took = time.monotonic() - t
    out, err = capfd.readouterr()
    assert out == "" and err == ""  # ur-rtde's own prints are not shown
    message = str(info.value)
    assert "\n" not in message and message.startswith(SPEC + ": ")
    return message, took


def _free(port: int) -> bool:
    """Nothing listens on the port (a connection is refused)."""
    try:
        socket.create_connection((HOST, port), timeout=1.0).close()
    except ConnectionRefusedError:
        return True
    except OSError:
        return False
    return False


def test_no_controller_at_the_host_fails_in_one_line_at_once(capfd):
    if not all(_free(port) for port in PORTS):
        pytest.skip(f"something listens on {HOST} ports {PORTS}")
    message, took = _one_line_failure(capfd)
    assert took < 5.0 and "refused" in message.lower()


def test_ports_that_accept_and_never_answer_fail_in_one_line_within_5_s(capfd):
    listeners = []
    try:
        for port in PORTS:
            s = socket.socket()
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # past tests' TIME_WAIT
            listeners.append(s)
            try:
                s.bind((HOST, port))
            except OSError:
                pytest.skip(f"{HOST}:{port} is taken")
            s.listen(4)  # the kernel accepts the connection; nothing ever answers
        message, took = _one_line_failure(capfd)
    finally:
        for s in listeners:
            s.close()
    assert took < 5.0 and "no answer within" in message


def test_ur_rtde_s_own_prints_are_captured_and_its_failure_is_one_line(capfd, monkeypatch):
    """With the probe out of the way, ur-rtde's constructors meet the refused ports themselves:
    what they print goes to the log, what they raise becomes one line."""
    import rtde_receive

    from app.rig import ur
    from app.rig.device_calls import captured_output

    if not all(_free(port) for port in PORTS):
        pytest.skip(f"something listens on {HOST} ports {PORTS}")
    with captured_output() as said:
        with pytest.raises(RuntimeError):
            rtde_receive.RTDEReceiveInterface(HOST)
    assert any("Connection refused" in line for line in said), said  # ur-rtde's own print
    assert capfd.readouterr() == ("", "")
    monkeypatch.setattr(ur, "probe", lambda host, timeout_s: None)
    message, _ = _one_line_failure(capfd)
    assert "could not connect" in message.lower()  # ur-rtde's own words, one line


def test_the_rig_command_says_why_in_one_line_when_the_ur_is_not_there(capsys):
    from app.cli.main import main

    if not all(_free(port) for port in PORTS):
        pytest.skip(f"something listens on {HOST} ports {PORTS}")
    t = time.monotonic()
    assert main(["rig", "--robot", SPEC, "--port", "0"] + sum(
        (["--set", f"{k}={v}"] for k, v in RIG.items()), [])) == 2
    assert time.monotonic() - t < 5.0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"handeye-dashboard: {SPEC}: ")
