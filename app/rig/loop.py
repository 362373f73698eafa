"""The rig's control loop: one camera frame in, one safe command out.

Each :meth:`RigLoop.step` (at the camera's frame rate, ``preset.frame_dt_s``):
1. the loop's own clock rule: a period longer than the frame period plus rig.deadline_margin_s
   while armed is a stop (the watchdog of proc.py checks the same from outside the loop);
2. the robot is told the time that passed (the simulated robot integrates its held command);
   the camera gives its frame (None: the source has ended, a stop);
3. the frame is measured by image mode's detector (handeye_core.imaging.detect) and
   noise.sigma_px is not added (the camera's own noise is real here); nothing found: the law
   is given the last measurement, and more than camera.max_lost_frames in a row is a stop;
4. the target p*(t) of the preset's scenario, t from the loop's start;
5. the law and the limits, in :meth:`RigLoop._command`: handeye_core.frame.control, what the
   simulation's frame calls: the law's compiled update, then the command limits (the speed clip,
   the workspace faces: safety.Limits.of), the law fed the applied command (anti-windup).
   While disarmed the law is held at rest on the measurement, so arming starts it as a run starts;
6. armed: the command (on the preset's two driven axes) to the robot, a hand outside the
   workspace box is a stop; disarmed: zero speed. The robot is kicked (devices.kick) every frame.
With ``--robot sim`` and ``--camera sim`` the preset's [[disturbance]] events act as in the
simulation, at the loop's time (events.py's functions): the input velocities and plant gains on
the simulated hand (devices.SimRobot, SimArm: the loop's start goes through the gate), the camera
bumps on the rendered camera (devices.SimCamera.at), the dropouts and image offsets on the
measurement (step 3). A real camera or robot is never disturbed.
Any exception in a step is a stop. A stop commands zero speed, disarms and is logged with its
reason (safety.StopLog).

No lock is held across the camera read, the detection or a robot call, so a stop from another
thread never waits on them. The arm gate (:class:`Gate` here, link.Link across processes) says
whether the arm may move; each step also reports its phase and a heartbeat to it, which the
watchdog of proc.py reads. :meth:`RigLoop.start` runs the loop on a thread of this process
(tests, the benchmark's baseline); proc.py runs it in a process of its own.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from handeye_core.controllers import LawRunner
from handeye_core.frame import control
from handeye_core.imaging import Detection, detect
from handeye_core.params import Preset
from handeye_core.scenarios import make_scenario
from handeye_core.session import preset_changes
from handeye_core.trace import IMAGE_COLUMNS

from app.rig import link as L
from app.rig.cameras import CameraSource
from app.rig.robots import Robot, kick, set_expiry
from app.rig.safety import Face, Limits, StopLog

MIN_PERIOD_S = 0.005  # a camera faster than 200 Hz is not what this loop is for
HISTORY = 4096  # rows kept for the page (and written by Record)
PERIODS_KEPT = 2000  # loop periods kept for the timing figures (16 s at 125 Hz)
#: The rig's rows: image mode's trace columns, the law's command before the limits, and whether
#: the arm was armed in that frame (1) or not (0).
RIG_COLUMNS: tuple[str, ...] = IMAGE_COLUMNS + ("u_law_x", "u_law_y", "armed")
RIG_INDEX = {name: i for i, name in enumerate(RIG_COLUMNS)}


@dataclass(frozen=True)
class CommandInfo:
    """What the limits did to one frame's command (mm/s, on the two driven axes)."""

    commanded: tuple[float, float] = (0.0, 0.0)  # the law's output
    applied: tuple[float, float] = (0.0, 0.0)  # what goes to the robot
    speed_limit: float = 0.0  # the clip on the speed's norm
    faces: tuple[Face, ...] = field(default_factory=tuple)  # faces that cut an axis

    @property
    def commanded_speed(self) -> float:
        return math.hypot(*self.commanded)

    @property
    def applied_speed(self) -> float:
        return math.hypot(*self.applied)

    @property
    def clipped(self) -> bool:
        """The speed clip cut the command (not only a face)."""
        return self.commanded_speed > self.speed_limit * (1 + 1e-9)


class Gate:
    """The arm gate in one process (tests, the thread mode): link.Link has the same methods
    across processes."""

    def __init__(self) -> None:
        self.armed = False

    def arm(self, generation: int | None = None) -> None:
        self.armed = True

    def drop(self) -> None:
        self.armed = False

    def phase(self, phase: int, now: float | None = None) -> None:
        pass

    def started(self, t0: float) -> None:
        pass  # the robot in this process keeps the loop's time itself (devices.SimRobot)

    def beat(self, now: float | None = None) -> None:
        pass


class RigLoop:
    """The rig's closed loop over a camera and a robot (see the module docstring)."""

    def __init__(self, preset: Preset, camera: CameraSource, robot: Robot,
                 clock: Callable[[], float] = time.monotonic, gate: Gate | L.Link | None = None):
        if preset.frame_dt_s < MIN_PERIOD_S:
            raise ValueError(f"rig mode runs at the camera's frame rate: camera.frame_period_s "
                             f"must be at least {MIN_PERIOD_S} s (got {preset.frame_dt_s:g} s); "
                             f"set camera.frame_period_s and controller.substeps "
                             f"(app/rig/config.py derives them)")
        self.camera, self.robot, self.clock = camera, robot, clock
        self.gate = gate if gate is not None else Gate()
        self.stops = StopLog()
        self._lock = threading.RLock()  # the loop's state against commands; never held over I/O
        self._cmd_lock = threading.Lock()  # orders a stop's zero speed after a command in flight
        self.preset = preset
        self.changes: list[dict] = []  # every live change: t_s, key, old, new (the session)
        self.law = LawRunner(preset)
        self.limits = Limits(preset)
        self.scenario = make_scenario(preset.scenario)
        self.fresh = True  # the law starts at rest on the next measurement
        self.t0: float | None = None
        self.last_tick: float | None = None
        self.held: tuple[float, float] | None = None
        self.lost_in_a_row = 0
        self.ended = False  # the camera has no more frames
        self.rows: deque[np.ndarray] = deque(maxlen=HISTORY)
        self.periods: deque[float] = deque(maxlen=PERIODS_KEPT)
        self.frame: np.ndarray | None = None
        self.detection: Detection | None = None
        self.info = CommandInfo(speed_limit=self.limits.speed)
        self.truth_px: tuple[float, float] | None = None  # a sim camera's exact projection
        self._thread: threading.Thread | None = None
        self._quit = threading.Event()
        set_expiry(robot, preset.rig.command_expiry_s)

    @property
    def armed(self) -> bool:
        return self.gate.armed

    # -- commands (any thread) --------------------------------------------------------------------
    def arm(self, generation: int | None = None) -> str:
        """Allow motion from the next frame on; refused (with why) when it is not safe to.
        ``generation``: the gate's, carried by an Arm request from the page's process."""
        with self._lock:
            if self.ended:
                return "the camera has no more frames"
            if self.held is None or self.lost_in_a_row:
                return "no marker detected in the last frame"
            if not self.limits.inside(self.robot.position()):
                return "the hand is outside the workspace box"
            self.fresh = True
            self.gate.arm(generation)
            return ""

    def disarm(self, reason: str = "disarmed by the user") -> None:
        self.stop(reason)

    def stop(self, reason: str, log: bool = True) -> None:
        """Zero speed, disarm, log why. The gate closes first: a command computed before the stop
        is not sent (the step checks the gate under _cmd_lock)."""
        self.gate.drop()
        try:
            with self._cmd_lock:
                self.robot.stop()
        finally:
            if log:
                self.stops.add(self.t(), reason)

    def set_preset(self, preset: Preset) -> None:
        """New gains (and target, limits) from the next frame on; the law keeps its state."""
        with self._lock:
            if preset.frame_dt_s < MIN_PERIOD_S:
                raise ValueError(f"camera.frame_period_s must stay at least {MIN_PERIOD_S} s")
            kind_changed = preset.controller.kind != self.preset.controller.kind
            t = self.t()
            self.changes += [{"t_s": t, "key": k, "old": a, "new": b}
                             for k, a, b in preset_changes(self.preset, preset)]
            self.preset = preset
            self.law.set_params(preset)
            self.limits = Limits(preset)
            self.scenario = make_scenario(preset.scenario)
            self.fresh = self.fresh or kind_changed
            set_expiry(self.robot, preset.rig.command_expiry_s)
            for device in (self.camera, self.robot):  # a sim device's events (a sim arm: proc.py)
                getattr(device, "set_events", lambda _p: None)(preset)

    def t(self) -> float:
        return 0.0 if self.t0 is None else self.clock() - self.t0

    # -- the loop ---------------------------------------------------------------------------------
    def step(self, now: float | None = None) -> None:
        """One frame (module docstring); any exception in it is a stop."""
        now = self.clock() if now is None else now
        try:
            self._step(now)
        except Exception as exc:  # noqa: BLE001 (any doubt is a stop; the reason is shown)
            self.stop(f"exception in the control loop: {type(exc).__name__}: {exc}")
        finally:
            self.gate.beat()
            self.gate.phase(L.WAIT)

    def _step(self, now: float) -> None:
        gate, p = self.gate, self.preset
        period = p.frame_dt_s
        if self.t0 is None:
            self.t0 = now
            getattr(gate, "started", lambda _t0: None)(now)  # the sim arm's events start here
        gate.phase(L.ROBOT)
        if self.last_tick is not None:
            elapsed = now - self.last_tick
            self.periods.append(elapsed)
            late = elapsed - period
            if self.armed and late > p.rig.deadline_margin_s:
                self.stop(f"deadline missed: a period of {1000 * elapsed:.0f} ms against "
                          f"{1000 * period:.0f} ms (margin "
                          f"{1000 * p.rig.deadline_margin_s:.0f} ms)")
            self.robot.tick(elapsed)
        self.last_tick = now
        gate.phase(L.CAMERA)
        t = now - self.t0
        getattr(self.camera, "at", lambda _t: None)(t)  # a sim camera's bumps
        frame = self.camera.read()
        if frame is None:
            if not self.ended:
                self.ended = True
                self.stop("the camera has no more frames")
            return
        truth = getattr(self.camera, "true_px", lambda: None)()
        gate.phase(L.DETECT)
        det = detect(frame, p.marker)
        gate.phase(L.ROBOT)
        w = self.robot.position()
        # a sim camera's measurement events, as the kernel's: a dropout gives the law the last
        # measurement, an image offset shifts the detection
        events = getattr(self.camera, "measurement", None)
        drop, ox, oy = events(t) if events is not None else (False, 0.0, 0.0)
        gate.phase(L.LAW)
        with self._lock:
            self.frame, self.truth_px, self.detection = frame, truth, det
            if drop and self.held is not None:
                pass  # no new measurement
            elif det.found:
                self.lost_in_a_row = 0
                self.held = (det.x_px + ox, det.y_px + oy)
            else:
                self.lost_in_a_row += 1
            lost = self.lost_in_a_row
            armed = self.armed
            rx, ry = self.scenario.target(t)
            info = CommandInfo(speed_limit=self.limits.speed)
            if self.held is not None:
                mx, my = self.held
                if self.fresh or not armed:  # disarmed: the law rests on the measurement
                    self.law.reset(mx, my, rx, ry, *w)
                    self.fresh = False
            else:
                mx = my = math.nan
            why = ""
            if armed and lost > p.camera.max_lost_frames:
                why = (f"marker lost for {lost} frames (camera.max_lost_frames "
                       f"= {p.camera.max_lost_frames}; {det.why})")
            elif armed and not self.limits.inside(w):
                why = f"the hand left the workspace box at {np.round(w, 1).tolist()} mm"
            elif armed and self.held is not None:
                _, _, info = self._command(mx, my, rx, ry, w, period)
            z = self.law.z.copy()
            ix, iy = self.law.ix, self.law.iy
        if why:
            self.stop(why)
        v = np.zeros(3)
        v[ix], v[iy] = info.applied
        gate.phase(L.ROBOT)
        with self._cmd_lock:
            sent = self.armed  # checked under the lock: a stop since then sends zero, after this
            self.robot.speed(v if sent else np.zeros(3))
        kick(self.robot)
        if not sent:
            info = CommandInfo(speed_limit=info.speed_limit)
        ux, uy = info.applied
        row = np.array([t, *(truth or (math.nan, math.nan)), mx, my, rx, ry, ux, uy, *w, *z,
                        0.0 if det.found else 1.0, *info.commanded, 1.0 if sent else 0.0])
        with self._lock:
            self.info = info
            self.rows.append(row)

    def _command(self, mx: float, my: float, rx: float, ry: float, w: np.ndarray,
                 period: float) -> tuple[float, float, CommandInfo]:
        """The law and the limits of one armed frame: (ux, uy applied, mm/s; what the limits
        did). The core's frame.control, the simulation's own: the law's update, then the command
        limits (safety.Limits.of: the speed clip, the workspace faces), the law fed the applied
        command (controller.feed_applied). A non-finite command is an error, so a stop."""
        law = self.law
        # the faces bound the command over its whole life on the robot (rig.command_expiry_s, at
        # least two frames), not one frame: a late next frame cannot carry the hand past a face
        horizon = max(period, self.preset.rig.command_expiry_s)
        lim = self.limits.of(law.ix, law.iy, w, horizon, self.preset.controller.feed_applied)
        ux, uy, cx, cy = control(law.law.law_id, law.c, law.p, law.cam, lim, False, mx, my, rx,
                                 ry, float(w[0]), float(w[1]), float(w[2]), law.ix, law.iy,
                                 law.fdt, law.h, law.n, law.z)
        if not (math.isfinite(ux) and math.isfinite(uy)):
            raise ArithmeticError(f"the law's command is not finite (u = {cx}, {cy}): it "
                                  f"diverged")
        faces = self.limits.faces(lim, law.ix, law.iy, (cx, cy))
        return ux, uy, CommandInfo((cx, cy), (ux, uy), self.limits.speed, tuple(faces))

    def timing(self) -> dict[str, float] | None:
        """The measured loop period and its jitter (|period - frame period|), p50 and p99, s."""
        with self._lock:
            if len(self.periods) < 2:
                return None
            a = np.asarray(self.periods)
            period = self.preset.frame_dt_s
        return timing_of(a, period)

    def snapshot(self) -> np.ndarray:
        """The kept rows (RIG_COLUMNS)."""
        with self._lock:
            return np.array(self.rows) if self.rows else np.zeros((0, len(RIG_COLUMNS)))

    # -- the thread -------------------------------------------------------------------------------
    def start(self) -> None:
        self._thread = threading.Thread(target=self.run, name="rig-loop", daemon=True)
        self._thread.start()

    def run(self, quit: threading.Event | None = None) -> None:
        """Step at the frame rate until ``quit`` (default: close()) is set."""
        quit = quit or self._quit
        next_t = self.clock()
        while not quit.is_set():
            self.step()
            next_t += self.preset.frame_dt_s
            delay = next_t - self.clock()
            if delay < -self.preset.frame_dt_s:
                next_t = self.clock()  # far behind: do not race to catch up
            quit.wait(max(delay, 0.0))

    def close(self, reason: str = "the rig was shut down") -> None:
        """Stop the arm (with reason), end the thread, release the devices."""
        self._quit.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=5.0)
        self.stop(reason)  # logged even when disarmed: the shutdown is a stop of its own
        try:
            self.robot.stop()
        finally:
            self.robot.close()
            self.camera.close()


def timing_of(periods: np.ndarray, frame_s: float) -> dict[str, float]:
    """p50 / p99 of the periods and of the jitter |period - frame_s|, s."""
    jitter = np.abs(periods - frame_s)
    return {"period_p50": float(np.percentile(periods, 50)),
            "period_p99": float(np.percentile(periods, 99)),
            "jitter_p50": float(np.percentile(jitter, 50)),
            "jitter_p99": float(np.percentile(jitter, 99)), "n": float(len(periods))}
