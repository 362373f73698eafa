"""The rig's robots, behind one small interface (:class:`Robot`), world frame of the preset, mm
and mm/s: ``sim`` is the preset's simulated hand (kernel.hand_step through plant.Plant: its lag,
speed limit and kinematics) driven by the held command, with the preset's hand disturbances;
``mujoco`` is the dynamic UR5 of handeye_core.mujoco_plant (its joint servos' bandwidth and
delay, [mujoco]) driven the same way; :class:`SimArm` runs either on a thread of the page's
process behind the shared block (link.py), :class:`LinkedRobot` is the loop process's side of
it. The UR arm is app/rig/ur.py's."""

from __future__ import annotations

import logging
import math
import threading
import time
from typing import Protocol

import numpy as np

from handeye_core import kernel as K
from handeye_core.camera import Camera
from handeye_core.errors import PresetError
from handeye_core.members import pack_hand
from handeye_core.params import Preset
from handeye_core.plant import Plant

from app.rig.link import Link

log = logging.getLogger(__name__)


class Robot(Protocol):
    """A robot the loop drives. Two optional methods make its commands expire on its own side
    (called through :func:`kick` and :func:`set_expiry`, no-ops when a robot lacks them):
    ``set_expiry(seconds)`` once at start, then ``kick()`` every frame; a robot that misses a
    kick for longer than the expiry stops by itself (the simulated arm: a command older than the
    expiry is zero speed; a UR: ur-rtde's ``setWatchdog`` / ``kickWatchdog``)."""

    def position(self) -> np.ndarray: ...  # the hand in the world, mm
    def speed(self, v_mm_s: np.ndarray) -> None: ...  # hold this hand velocity (world, mm/s)
    def stop(self) -> None: ...  # zero speed now
    def tick(self, elapsed_s: float) -> None: ...  # time passed since the last tick
    def close(self) -> None: ...


def kick(robot: Robot) -> None:
    """Tell the robot the loop is alive (each frame); a no-op for a robot without ``kick``."""
    getattr(robot, "kick", lambda: None)()


def set_expiry(robot: Robot, seconds: float) -> None:
    """Ask the robot to stop by itself when no command or kick came for ``seconds`` (no-op for a
    robot without ``set_expiry``)."""
    getattr(robot, "set_expiry", lambda s: None)(seconds)


class SimRobot:
    """The preset's simulated hand, holding the last commanded velocity between ticks until the
    command expires (rig.command_expiry_s of simulated time: then it is zero speed)."""

    def __init__(self, preset: Preset):
        cam = Camera.from_params(preset.camera)
        start = cam.back_project(preset.robot.start_px, preset.robot.start_depth_mm)
        self.dt = preset.sim.dt_s
        self.plant = Plant(preset.robot, preset.arm, self.dt, start)
        self.axes = [("xyz".index(a)) for a in preset.robot.axis_map]
        self.command = np.zeros(3)
        self.expiry_s = preset.rig.command_expiry_s
        self.t = 0.0  # simulated time, s (the sum of the ticks)
        self.stamp = 0.0  # when the command was given, simulated s
        self._owed = 0.0
        # the preset's hand events (input velocities, plant gains: events.hand_at) from the run's
        # start on, a simulated time (None: not started, no event)
        self.plant.set_events(preset)
        self.run_t0: float | None = 0.0

    def position(self) -> np.ndarray:
        return np.array(self.plant.W)

    def joints(self) -> np.ndarray | None:
        """The arm's joint angles, rad (None for a point hand)."""
        return self.plant.q

    def speed(self, v_mm_s: np.ndarray) -> None:
        self.command = np.asarray(v_mm_s, dtype=float).copy()
        self.stamp = self.t

    def stop(self) -> None:
        self.command = np.zeros(3)

    def set_expiry(self, seconds: float) -> None:
        self.expiry_s = seconds

    def set_events(self, preset: Preset) -> None:
        """The hand's events of ``preset`` from the next step on (a live change of the preset)."""
        self.plant.set_events(preset)

    def kick(self) -> None:
        pass  # only a new command renews the expiry: a loop that kicks but commands nothing stops

    def tick(self, elapsed_s: float) -> None:
        """Integrate over the elapsed time, in steps of sim.dt_s: the command until it expires,
        zero speed after."""
        elapsed_s = max(elapsed_s, 0.0)
        live = min(max(self.stamp + self.expiry_s - self.t, 0.0), elapsed_s)
        end = self.t + elapsed_s
        self.t += live
        self._advance(live, self.command)
        if live < elapsed_s:
            self.command = np.zeros(3)  # expired
            self.t = end
            self._advance(elapsed_s - live, self.command)
        self.t = end

    def _advance(self, seconds: float, v: np.ndarray) -> None:
        start = self.t - (seconds + self._owed)  # simulated time of the first step to take
        self._owed += seconds
        n = int(self._owed / self.dt + 1e-9)
        if n:
            self._owed -= n * self.dt
            run_t = -math.inf if self.run_t0 is None else start - self.run_t0
            # the plant drives the two mapped axes: a command off them is never sent (loop.py)
            self.plant.advance(v[self.axes[0]], v[self.axes[1]], n, run_t)

    def close(self) -> None:
        self.stop()


def _mujoco_plant():
    """handeye_core.mujoco_plant, or the one line saying how to install MuJoCo."""
    from handeye_core import mujoco_plant

    if not mujoco_plant.available():
        raise RuntimeError(f"--robot mujoco / --camera mujoco need MuJoCo: {mujoco_plant.INSTALL}")
    return mujoco_plant


class MujocoRobot(SimRobot):
    """The dynamic UR5 in MuJoCo (handeye_core.mujoco_plant.MujocoArm) as the rig's robot: the
    held command goes through the kinematic arm's chain into the joint servos' targets at every
    mujoco.timestep_s, with the servos' bandwidth and delay; the command expires as
    :class:`SimRobot`'s does. It starts at rest on the preset's start (the arm's IK). A MuJoCo
    state that goes non-finite stops it for good: zero speed, and :meth:`position` raises."""

    def __init__(self, preset: Preset):
        mp = _mujoco_plant()
        arm_robot = preset.robot.model_copy(update={"kinematics": "arm"})
        super().__init__(preset.model_copy(update={"robot": arm_robot}))
        self.pf, self.pi = np.zeros(K.N_PF), np.zeros(K.N_PI, dtype=np.int64)
        s = np.zeros(K.N_S)
        s[K.S_W:K.S_W + 3] = self.plant.W
        pack_hand(self.pf, self.pi, s, arm_robot, preset.arm, preset.mujoco.timestep_s)
        try:
            self.arm = mp.MujocoArm(preset, self.plant.q)
        except PresetError as exc:
            raise RuntimeError(f"--robot mujoco: {exc.problems[0]}") from None
        self.dt = self.arm.h
        self.failed = ""

    def position(self) -> np.ndarray:
        if self.failed:
            raise RuntimeError(f"the MuJoCo arm stopped: {self.failed}")
        return self.arm.hand_mm().copy()

    def joints(self) -> np.ndarray | None:
        return self.arm.q()

    def stop(self) -> None:
        """Zero speed now: the servos' targets in flight (the delay) are dropped too, so they
        brake at once, as a UR's speedStop bypasses the servoJ lookahead."""
        self.command = np.zeros(3)
        self.arm.ring[:] = 0.0
        self.arm.v[:] = 0.0

    def _advance(self, seconds: float, v: np.ndarray) -> None:
        from handeye_core.mujoco_loop import UNSTABLE_REASON

        self._owed += seconds
        n = int(self._owed / self.dt + 1e-9)
        if not n or self.failed:
            return
        self._owed -= n * self.dt
        # the plant drives the two mapped axes: a command off them is never sent (loop.py)
        ok = self.arm.frame(self.pf, self.pi, float(v[self.axes[0]]), float(v[self.axes[1]]),
                            self.t, n * self.dt)
        if not ok:
            self.failed = UNSTABLE_REASON
            self.command = np.zeros(3)


class SimArm:
    """The simulated arm as a machine of its own: a thread of the page's process integrates a
    :class:`SimRobot` on the wall clock, driven by the command the loop's process writes into the
    shared block (link.py), and publishes the hand there. It honours the gate and the expiry
    itself, so a loop stuck in a camera read, or killed, cannot keep it moving: zero speed when
    the gate is closed, the command is older than rig.command_expiry_s or cannot be read."""

    def __init__(self, preset: Preset, link: Link, tick_s: float = 0.002, robot: str = "sim"):
        self.sim = MujocoRobot(preset) if robot == "mujoco" else SimRobot(preset)
        self.sim.run_t0 = None  # the events wait for the loop's start (link.start_time)
        self.link, self.tick_s = link, tick_s
        self._quit = threading.Event()
        self._lock = threading.Lock()  # the thread against halt()
        self.link.send_position(self.sim.position())
        self.link.send_joints(self.sim.joints())
        self._thread = threading.Thread(target=self._run, name="rig-sim-arm", daemon=True)
        self._thread.start()

    def applied(self, now: float) -> tuple[np.ndarray, float]:
        """(the speed the arm holds, its stamp), monotonic s: zero unless gated, fresh, readable."""
        got = self.link.command()
        if got is None or not self.link.armed:
            return np.zeros(3), now
        stamp, v = got
        if now - stamp > self.sim.expiry_s or not np.isfinite(v).all():
            return np.zeros(3), now
        return v, stamp

    def set_events(self, preset: Preset) -> None:
        """The hand's events of ``preset`` from the next tick on (a live change of the preset)."""
        with self._lock:
            self.sim.set_events(preset)

    def halt(self) -> None:
        """Zero speed now (the page's stop: it does not wait for the next tick)."""
        with self._lock:
            self.sim.stop()

    def _run(self) -> None:
        last = time.monotonic()
        while not self._quit.wait(self.tick_s):
            with self._lock:
                now = time.monotonic()
                v, stamp = self.applied(now)
                self.sim.command = v
                self.sim.stamp = self.sim.t - (last - stamp)  # the stamp on the simulated clock
                t0 = self.link.start_time()
                if self.sim.run_t0 is None and t0 is not None:
                    self.sim.run_t0 = self.sim.t - (last - t0)  # the loop's start, simulated
                self.sim.tick(now - last)
                last = now
                try:
                    w = self.sim.position()
                except RuntimeError:  # the MuJoCo arm went unstable: the loop's read stops it
                    self.link.send_failure()
                    continue
                self.link.send_joints(self.sim.joints(), now)
                self.link.send_position(w, now)

    def close(self) -> None:
        self._quit.set()
        self._thread.join(timeout=2.0)
        self.sim.stop()


class LinkedRobot:
    """The loop's side of a :class:`SimArm`: commands go into the shared block, the hand is read
    from it (the loop's process; the arm lives in the page's)."""

    def __init__(self, link: Link):
        self.link = link
        self._lock = threading.Lock()  # one writer of the command group (link.py) per process

    def position(self) -> np.ndarray:
        return self.link.position()

    def joints(self) -> np.ndarray | None:
        return self.link.joints()

    def speed(self, v_mm_s: np.ndarray) -> None:
        with self._lock:
            self.link.send_command(v_mm_s)

    def stop(self) -> None:
        with self._lock:
            self.link.send_command(np.zeros(3))

    def tick(self, elapsed_s: float) -> None:
        pass  # the arm moves on its own clock

    def close(self) -> None:
        self.stop()
