"""What keeps a real arm safe in rig mode: the speed clip, the workspace box, the stop log.

Every command goes through :meth:`Limits.clip` before it reaches the robot: its speed (vector
norm) is cut to the preset's rig.speed_limit_mm_s (and robot.speed_limit_mm_s when set), and on
every axis a component that would carry the hand past the workspace box [rig] within the next
frame is cut to reach the box's face and stop there. A hand found outside the box is a stop
(loop.py's watchdog). Each stop (why, when) goes into the :class:`StopLog` and the log.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass

import numpy as np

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

    def clip(self, v_mm_s: np.ndarray, w_mm: np.ndarray, period_s: float) -> np.ndarray:
        """The command v made safe for a hand at w over the next ``period_s``."""
        return self.clip_faces(v_mm_s, w_mm, period_s)[0]

    def clip_faces(self, v_mm_s: np.ndarray, w_mm: np.ndarray,
                   period_s: float) -> tuple[np.ndarray, list[Face]]:
        """(the safe command, the workspace faces that cut an axis of it)."""
        v = np.where(np.isfinite(v_mm_s), v_mm_s, 0.0).astype(float)
        norm = float(np.linalg.norm(v))
        if norm > self.speed:
            v *= self.speed / norm
        ahead = w_mm + v * period_s
        room_hi = np.maximum(self.hi - w_mm, 0.0) / period_s
        room_lo = np.minimum(self.lo - w_mm, 0.0) / period_s
        over, under = ahead > self.hi, ahead < self.lo
        faces = [Face("xyz"[i], "max", float(self.hi[i])) for i in np.flatnonzero(over)]
        faces += [Face("xyz"[i], "min", float(self.lo[i])) for i in np.flatnonzero(under)]
        v = np.where(over, np.minimum(v, room_hi), v)
        return np.where(under, np.maximum(v, room_lo), v), faces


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
