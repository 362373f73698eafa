"""What keeps a real arm safe in rig mode: the speed clip, the workspace box, the stop log.

Every command is cut by the loop's command limits (handeye_core/command.py, the rule the
simulation runs) before it reaches the robot, with the limits :meth:`Limits.of` gives a frame: its
speed (vector norm) is cut to the preset's rig.speed_limit_mm_s (and robot.speed_limit_mm_s when
set), and on every driven axis a component that would carry the hand past the workspace box [rig]
within the command's life on the robot (rig.command_expiry_s, the longest a command can act if
the next frame is late) is cut to reach the box's face by then: the hand slows down as it nears a
face and never passes it. The law is fed the applied
command (controller.feed_applied). A hand found outside the box is a stop (loop.py). Each stop
(why, when) goes into the :class:`StopLog` and the log.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from dataclasses import dataclass

import numpy as np

from handeye_core.command import CLIP_FACE_X, CLIP_FACE_Y, clip_code, frame_limits, limit
from handeye_core.params import Preset

log = logging.getLogger("handeye.rig")
TOLERANCE_MM = 0.01  # rounding of the hand's integration at a face is not leaving the box


class Limits:
    """The preset's speed limit and workspace box."""

    def __init__(self, preset: Preset):
        limits = [preset.rig.speed_limit_mm_s]
        if preset.robot.speed_limit_mm_s > 0.0:
            limits.append(preset.robot.speed_limit_mm_s)
        self.speed = min(limits)
        self.lo = np.asarray(preset.rig.workspace_min_mm, dtype=float)
        self.hi = np.asarray(preset.rig.workspace_max_mm, dtype=float)

    def inside(self, w_mm: np.ndarray) -> bool:
        """In the box, to 0.01 mm (a hand stopped at a face by clip is inside)."""
        return bool(((self.lo - TOLERANCE_MM <= w_mm) & (w_mm <= self.hi + TOLERANCE_MM)).all())

    def of(self, ix: int, iy: int, w_mm: np.ndarray, period_s: float,
           feed: bool) -> tuple[float, float, float, float, float, float]:
        """The command limits of one frame (command.frame_limits) for the driven robot axes ix,
        iy and the hand at w, for a command that acts at most ``period_s``: the speed clip always
        (it guards the arm), the law fed the applied command when ``feed``."""
        box = np.concatenate([self.lo, self.hi])
        return frame_limits(self.speed, box, ix, iy, float(w_mm[0]), float(w_mm[1]),
                            float(w_mm[2]), period_s, 1.0 if feed else 0.0)

    def faces(self, lim: tuple, ix: int, iy: int, law_u: tuple[float, float]) -> list[Face]:
        """The faces that cut the law's command law_u (mm/s) under the frame's limits lim."""
        code = clip_code(lim, *law_u)
        out = []
        sx, sy = limit((lim[0], -math.inf, math.inf, -math.inf, math.inf, 1.0), *law_u)
        for bit, axis, u, lo, hi in ((CLIP_FACE_X, ix, sx, lim[1], lim[2]),
                                     (CLIP_FACE_Y, iy, sy, lim[3], lim[4])):
            if code & bit:
                side = "max" if u > hi else "min"
                at = self.hi[axis] if side == "max" else self.lo[axis]
                out.append(Face("xyz"[axis], side, float(at)))
        return out


@dataclass(frozen=True)
class Face:
    """A face of the workspace box that cut one axis of a command."""

    axis: str  # "x", "y" or "z" (world)
    side: str  # "min" or "max"
    at_mm: float

    def label(self) -> str:
        return f"{self.axis} = {self.at_mm:g} mm ({self.side})"


@dataclass(frozen=True)
class Stop:
    """One stop of the arm: when (wall clock, and rig time) and why."""

    wall: float
    t_s: float
    reason: str

    def line(self) -> str:
        return f"{time.strftime('%H:%M:%S', time.localtime(self.wall))} (t = {self.t_s:.2f} s): " \
               f"{self.reason}"


class StopLog:
    """Every stop, oldest first; shared by the loop thread and the page (locked)."""

    def __init__(self, quiet: bool = False) -> None:
        self._lock = threading.Lock()
        self._stops: list[Stop] = []
        self.quiet = quiet  # the loop's process: its stops are logged by the page's, once

    def add(self, t_s: float, reason: str, wall: float | None = None) -> Stop:
        stop = Stop(time.time() if wall is None else wall, t_s, reason)
        with self._lock:
            self._stops.append(stop)
        if not self.quiet:
            log.warning("rig stopped: %s", reason)
        return stop

    def all(self) -> list[Stop]:
        with self._lock:
            return list(self._stops)
