"""The rig's control loop: one camera frame in, one safe command out, on its own thread.

Each :meth:`RigLoop.step` (at the camera's frame rate, ``preset.frame_dt_s``):
1. the watchdog's clock rule: a period longer than the frame period plus rig.deadline_margin_s
   while armed is a stop;
2. the robot is told the time that passed (the simulated robot integrates its held command);
   the camera gives its frame (None: the source has ended, a stop);
3. the frame is measured by image mode's detector (handeye_core.imaging.detect) and
   noise.sigma_px is not added (the camera's own noise is real here); nothing found: the law
   is given the last measurement, and more than camera.max_lost_frames in a row is a stop;
4. the target p*(t) of the preset's scenario, t from the loop's start;
5. the law: the very compiled reset/update the simulation calls (controllers.LawRunner). While
   disarmed it is held at rest on the measurement, so arming starts it as a run starts;
6. armed: the command (on the preset's two driven axes) through safety.Limits.clip to the robot,
   a hand outside the workspace box is a stop; disarmed: zero speed.
Any exception in a step is a stop. A stop commands zero speed, disarms and is logged with its
reason (safety.StopLog). The thread measures its period and jitter (std of the period).

It is a Python thread: OpenCV and numba release the GIL in their work, but the dashboard's
Python still competes for it (the measured period and jitter say how much); research code that
drives a UR at its 125-500 Hz puts RTDE in a process of its own, which this loop at camera rate
(10-30 Hz) does not need.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from collections.abc import Callable

import numpy as np

from handeye_core.controllers import LawRunner
from handeye_core.imaging import Detection, detect
from handeye_core.params import Preset
from handeye_core.scenarios import make_scenario
from handeye_core.session import preset_changes
from handeye_core.trace import IMAGE_COLUMNS

from app.rig.devices import CameraSource, Robot
from app.rig.safety import Limits, StopLog

MIN_PERIOD_S = 0.005  # a camera faster than 200 Hz is not what this loop is for
HISTORY = 4096  # rows kept for the page (and written by Record)


class RigLoop:
    """The rig's closed loop over a camera and a robot (see the module docstring)."""

    def __init__(self, preset: Preset, camera: CameraSource, robot: Robot,
                 clock: Callable[[], float] = time.monotonic):
        if preset.frame_dt_s < MIN_PERIOD_S:
            raise ValueError(f"rig mode runs at the camera's frame rate: camera.frame_period_s "
                             f"must be at least {MIN_PERIOD_S} s (got {preset.frame_dt_s:g} s); "
                             f"pass --set camera.frame_period_s=0.04")
        self.camera, self.robot, self.clock = camera, robot, clock
        self.stops = StopLog()
        self._lock = threading.RLock()  # guards everything below against the page's thread
        self.preset = preset
        self.changes: list[dict] = []  # every live change: t_s, key, old, new (the session)
        self.law = LawRunner(preset)
        self.limits = Limits(preset)
        self.scenario = make_scenario(preset.scenario)
        self.armed = False
        self.fresh = True  # the law starts at rest on the next measurement
        self.t0: float | None = None
        self.last_tick: float | None = None
        self.held: tuple[float, float] | None = None
        self.lost_in_a_row = 0
        self.ended = False  # the camera has no more frames
        self.rows: deque[np.ndarray] = deque(maxlen=HISTORY)
        self.periods: deque[float] = deque(maxlen=200)
        self.frame: np.ndarray | None = None
        self.detection: Detection | None = None
        self.truth_px: tuple[float, float] | None = None  # a sim camera's exact projection
        self._thread: threading.Thread | None = None
        self._quit = threading.Event()

    # -- commands (any thread) --------------------------------------------------------------------
    def arm(self) -> str:
        """Allow motion from the next frame on; refused (with why) when it is not safe to."""
        with self._lock:
            if self.ended:
                return "the camera has no more frames"
            if self.held is None or self.lost_in_a_row:
                return "no marker detected in the last frame"
            if not self.limits.inside(self.robot.position()):
                return "the hand is outside the workspace box"
            self.armed, self.fresh = True, True
            return ""

    def disarm(self, reason: str = "disarmed by the user") -> None:
        self.stop(reason)

    def stop(self, reason: str) -> None:
        """Zero speed, disarm, log why (the watchdog's one way to stop)."""
        with self._lock:
            try:
                self.robot.stop()
            finally:
                self.armed = False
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

    def t(self) -> float:
        return 0.0 if self.t0 is None else self.clock() - self.t0

    # -- the loop ---------------------------------------------------------------------------------
    def step(self, now: float | None = None) -> None:
        """One frame (module docstring); any exception in it is a stop."""
        now = self.clock() if now is None else now
        with self._lock:
            try:
                self._step(now)
            except Exception as exc:  # noqa: BLE001 (any doubt is a stop; the reason is shown)
                self.stop(f"exception in the control loop: {type(exc).__name__}: {exc}")

    def _step(self, now: float) -> None:
        p = self.preset
        period = p.frame_dt_s
        if self.t0 is None:
            self.t0 = now
        if self.last_tick is not None:
            elapsed = now - self.last_tick
            self.periods.append(elapsed)
            late = elapsed - period
            if self.armed and late > p.rig.deadline_margin_s:
                self.stop(f"deadline missed: a period of {1000 * elapsed:.0f} ms against "
                          f"{1000 * period:.0f} ms (margin {1000 * p.rig.deadline_margin_s:.0f} ms)")
            self.robot.tick(elapsed)
        self.last_tick = now
        frame = self.camera.read()
        if frame is None:
            if not self.ended:
                self.ended = True
                self.stop("the camera has no more frames")
            return
        self.frame = frame
        self.truth_px = getattr(self.camera, "true_px", lambda: None)()
        det = detect(frame, p.marker)
        self.detection = det
        if det.found:
            self.lost_in_a_row = 0
            self.held = (det.x_px, det.y_px)
        else:
            self.lost_in_a_row += 1
            if self.armed and self.lost_in_a_row > p.camera.max_lost_frames:
                self.stop(f"marker lost for {self.lost_in_a_row} frames (camera.max_lost_frames "
                          f"= {p.camera.max_lost_frames}; {det.why})")
        w = self.robot.position()
        t = now - self.t0
        rx, ry = self.scenario.target(t)
        ux = uy = 0.0
        if self.held is not None:
            mx, my = self.held
            if self.fresh or not self.armed:  # disarmed: the law rests on the measurement
                self.law.reset(mx, my, rx, ry, *w)
                self.fresh = False
            if self.armed:
                ux, uy = self.law.update(rx, ry, mx, my, *w)
        else:
            mx = my = math.nan
        v = np.zeros(3)
        if self.armed:
            if not self.limits.inside(w):
                self.stop(f"the hand left the workspace box at {np.round(w, 1).tolist()} mm")
            else:
                v[self.law.ix], v[self.law.iy] = ux, uy
                v = self.limits.clip(v, w, period)
                ux, uy = float(v[self.law.ix]), float(v[self.law.iy])
        if self.armed:
            self.robot.speed(v)
        else:
            self.robot.speed(np.zeros(3))
            ux = uy = 0.0
        truth = self.truth_px or (math.nan, math.nan)
        row = np.array([t, truth[0], truth[1], mx, my, rx, ry, ux, uy, *w, *self.law.z,
                        0.0 if det.found else 1.0])
        self.rows.append(row)

    def timing(self) -> tuple[float | None, float | None]:
        """The measured loop period and its jitter (standard deviation), s."""
        with self._lock:
            if len(self.periods) < 2:
                return None, None
            a = np.asarray(self.periods)
            return float(a.mean()), float(a.std())

    def snapshot(self) -> np.ndarray:
        """The kept rows (IMAGE_COLUMNS)."""
        with self._lock:
            return np.array(self.rows) if self.rows else np.zeros((0, len(IMAGE_COLUMNS)))

    # -- the thread -------------------------------------------------------------------------------
    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="rig-loop", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        next_t = self.clock()
        while not self._quit.is_set():
            self.step()
            next_t += self.preset.frame_dt_s
            delay = next_t - self.clock()
            if delay < -self.preset.frame_dt_s:
                next_t = self.clock()  # far behind: do not race to catch up
            self._quit.wait(max(delay, 0.0))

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
