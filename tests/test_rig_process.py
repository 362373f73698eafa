"""The rig loop in its own process (app/rig/proc.py), and the stops that do not depend on it: the
watchdog of the page's process, the gate in the shared block, the command expiry of the simulated
arm. Each test drives a device made to misbehave (tests/rig_fakes.py) and kills what it started.

The hand's motion is the independent witness: the simulated arm integrates on its own thread, so
how far it moved after a fault, against rig.speed_limit_mm_s x the allowed time, says whether the
arm was really stopped in time (the time allowed is stretched by the machine's load)."""

from __future__ import annotations

import functools
import multiprocessing as mp
import os
import signal
import time
from pathlib import Path

import numpy as np
import pytest

from handeye_core.presets import load_builtin

import rig_fakes
from app.rig import link as L
from app.rig.robots import SimArm
from app.rig.proc import RigProcess
from helpers import load_stretch, wait_for

FRAME_S, MARGIN_S, LIMIT = 0.04, 0.05, 100.0
RIG = {"camera.frame_period_s": FRAME_S, "controller.substeps": 40,
       "rig.deadline_margin_s": MARGIN_S, "rig.speed_limit_mm_s": LIMIT}


def _preset(**over):
    return load_builtin("paper-simulation", {**RIG, **over})


def _started(p, devices=None) -> RigProcess:
    rig = RigProcess(p, "sim", "sim", devices=devices)
    rig.start()
    return rig


def _armed_and_moving(rig: RigProcess) -> None:
    """Arm (a loaded machine may refuse until a frame is on time) and wait for motion."""
    why = ["not tried"]

    def arm() -> bool:
        why[0] = rig.arm()
        return not why[0]

    wait_for(arm, 20.0, f"Arm to be accepted (last refusal: {why[0]})")
    w = rig.sim_arm.sim.position()
    wait_for(lambda: np.linalg.norm(rig.sim_arm.sim.position() - w) > 5.0, 10.0, "the arm to move")


def _still(arm: SimArm, over_s: float = 0.3) -> bool:
    w = arm.sim.position()
    time.sleep(over_s)
    return bool(np.array_equal(arm.sim.position(), w))


def _last_reason(rig: RigProcess) -> str:
    stops = rig.stops.all()
    return stops[-1].reason if stops else ""


@pytest.mark.parametrize("what", ["camera", "robot"])
def test_a_hung_device_call_is_zero_speed_within_two_frames_plus_the_margin(tmp_path, what):
    """A camera read (or a robot call) that hangs for 10 s: the watchdog, outside the loop,
    stops the arm and says where the loop is stuck."""
    trigger = tmp_path / "hang"
    fake = rig_fakes.hanging_camera if what == "camera" else rig_fakes.hanging_robot
    rig = _started(_preset(), functools.partial(fake, str(trigger)))
    try:
        _armed_and_moving(rig)
        w0 = rig.sim_arm.sim.position()
        trigger.touch()
        wait_for(lambda: not rig.armed, 5.0, "the watchdog to disarm")
        reason = _last_reason(rig)
        assert reason.startswith("watchdog: the control loop missed its period"), reason
        stuck_in = "camera.read()" if what == "camera" else "the robot call"
        assert f"it is in {stuck_in}" in reason
        assert _still(rig.sim_arm)  # zero speed while the loop is still stuck
        assert rig.phase()[0] == stuck_in and rig.phase()[1] > 0.3
        moved = float(np.linalg.norm(rig.sim_arm.sim.position() - w0))
        allowed_s = (2 * FRAME_S + MARGIN_S) * load_stretch()
        assert moved <= LIMIT * allowed_s + 1.0, (moved, allowed_s)
    finally:
        rig.close()
    assert not rig.child.is_alive()


def test_stop_and_disarm_answer_while_a_camera_read_hangs(tmp_path):
    """Stop is pressed while the loop hangs in camera.read() (a margin long enough that the
    watchdog has not fired yet): it answers at once and the arm stops."""
    trigger = tmp_path / "hang"
    rig = _started(_preset(**{"rig.deadline_margin_s": 3.0}),
                   functools.partial(rig_fakes.hanging_camera, str(trigger)))
    try:
        _armed_and_moving(rig)
        trigger.touch()
        wait_for(lambda: rig.phase() >= ("camera.read()", 0.2) and rig.phase()[0] ==
                 "camera.read()", 5.0, "the loop to hang in camera.read()")
        assert rig.armed  # the watchdog's 3 s margin has not run out
        t = time.monotonic()
        rig.stop("Stop pressed")
        took = time.monotonic() - t
        assert not rig.armed and _last_reason(rig) == "Stop pressed"
        assert took < 0.1 * load_stretch(), took
        assert _still(rig.sim_arm)
        t = time.monotonic()
        rig.disarm()
        assert time.monotonic() - t < 0.1 * load_stretch()
        assert rig.arm().startswith("the control loop has not finished a frame")  # not re-armed
    finally:
        rig.close()
    assert not rig.child.is_alive()


def test_a_sigkilled_loop_process_stops_the_arm_within_the_expiry():
    """Only the arm's expiry is at work here: a stand-in loop process renews a command, no
    watchdog runs, and the process is killed with SIGKILL."""
    p = _preset(**{"rig.command_expiry_s": 0.2})
    block = L.new_block()
    link = L.Link(block)
    arm = SimArm(p, link)
    ctx = mp.get_context("spawn")
    child = ctx.Process(target=rig_fakes.command_forever, args=(block, (0.0, 80.0, 0.0), 0.02),
                        daemon=True)
    child.start()
    try:
        link.arm(link.generation())  # the gate open, as an accepted Arm leaves it
        w = arm.sim.position()
        wait_for(lambda: arm.sim.position()[1] - w[1] > 5.0, 20.0, "the arm to move")
        os.kill(child.pid, signal.SIGKILL)
        child.join(5.0)
        w_kill = arm.sim.position()
        deadline = 0.2 * load_stretch() + 0.05
        time.sleep(deadline)
        assert _still(arm)  # stopped by the expiry alone
        moved = arm.sim.position()[1] - w_kill[1]
        assert 0.0 <= moved <= 80.0 * deadline + 1.0
        assert link.armed  # nobody closed the gate: the expiry did it
    finally:
        if child.is_alive():
            child.kill()
        child.join(5.0)
        arm.close()


def test_a_sigkilled_rig_loop_is_reported_and_the_arm_stops():
    rig = _started(_preset())
    try:
        _armed_and_moving(rig)
        os.kill(rig.child.pid, signal.SIGKILL)
        # under load the missed period may be seen first (the heartbeat stops before the
        # kernel has reaped the child): the death is then reported right after it
        wait_for(lambda: _last_reason(rig) ==
                 "watchdog: the control loop's process ended (exit code -9)", 5.0,
                 "the watchdog to report the dead loop")
        assert not rig.armed
        assert _still(rig.sim_arm)
        assert rig.arm() == "the control loop's process ended (exit code -9)"
    finally:
        rig.close()


def test_the_process_loop_tracks_like_the_thread_and_a_late_arm_answer_is_void(tmp_path):
    """The loop in its process closes the loop (rows come back, with the armed flag), and the
    gate's generations: an Arm that carries a generation from before a stop does not arm."""
    rig = _started(_preset())
    try:
        _armed_and_moving(rig)
        gen = rig.link.generation()
        rig.stop("Stop pressed")
        rig.link.arm(gen)  # what a late answer to an earlier Arm writes
        assert not rig.armed
        wait_for(lambda: len(rig.snapshot()) > 10, 10.0, "rows")
        from app.rig.loop import RIG_INDEX
        armed = rig.snapshot()[:, RIG_INDEX["armed"]]
        assert set(np.unique(armed)) == {0.0, 1.0}
    finally:
        rig.close()


def test_a_child_that_cannot_open_its_devices_is_one_line(tmp_path, monkeypatch):
    # A short relative name: an echoed word is cut at 80 characters, and a tmp path can be longer.
    monkeypatch.chdir(tmp_path)
    p = _preset()
    rig = RigProcess(p, "missing.avi", "sim")
    with pytest.raises(RuntimeError, match="--camera .*missing.avi"):
        rig.start()
    assert not rig.child.is_alive()
    assert Path(tmp_path).exists()


def test_closing_while_a_camera_read_hangs_ends_within_two_seconds(tmp_path):
    """Ctrl-C (the page's close) while the loop's process is stuck in a slow camera read: the
    arm stops at once, the child that cannot answer is killed, and close returns in 2 s."""
    trigger = tmp_path / "hang"
    rig = _started(_preset(**{"rig.deadline_margin_s": 3.0}),
                   functools.partial(rig_fakes.hanging_camera, str(trigger)))
    try:
        _armed_and_moving(rig)
        trigger.touch()
        wait_for(lambda: rig.phase()[0] == "camera.read()" and rig.phase()[1] > 0.2, 5.0,
                 "the loop to hang in camera.read()")
    finally:
        t = time.monotonic()
        rig.close("Ctrl-C")
        took = time.monotonic() - t
    assert not rig.child.is_alive()
    assert _last_reason(rig) == "Ctrl-C" and _still(rig.sim_arm)
    assert took <= 2.0 * load_stretch(), took
