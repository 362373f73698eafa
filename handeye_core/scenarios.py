"""Target trajectories in the image: the paper's circle and step task, a figure eight, a square.

Each scenario is a pure function of time: ``target(t)`` gives (x, y) px as plain floats for the
simulation's hot loop, ``targets(t)`` the same for an array of times (trails, batch runs).
"""

from __future__ import annotations

import bisect
import math
from typing import Protocol

import numpy as np

from .params import ScenarioParams


class Scenario(Protocol):
    """What the simulation needs of a target trajectory."""

    def target(self, t: float) -> tuple[float, float]: ...

    def targets(self, t: np.ndarray) -> np.ndarray: ...

    def is_final(self, t: float) -> bool:
        """True once the target is in its final state (a step task can then stop on reach)."""
        ...


class Circle:
    """p*(t) = centre + radius (sin(w t + phase), cos(w t + phase)) (paper eq. 14)."""

    def __init__(self, radius: float, rate: float, centre: tuple[float, float], phase: float):
        self.radius, self.rate, self.phase = radius, rate, phase
        self.cx, self.cy = centre

    def target(self, t: float) -> tuple[float, float]:
        a = self.rate * t + self.phase
        return self.cx + self.radius * math.sin(a), self.cy + self.radius * math.cos(a)

    def targets(self, t: np.ndarray) -> np.ndarray:
        a = self.rate * np.asarray(t, dtype=float) + self.phase
        return np.stack([self.cx + self.radius * np.sin(a), self.cy + self.radius * np.cos(a)], -1)

    def is_final(self, t: float) -> bool:
        return False


class Steps:
    """Still targets that jump at given times; final once the last one is shown."""

    def __init__(self, times: list[float], points: list[tuple[float, float]]):
        self.times, self.points = times, points
        self._array = np.asarray(points, dtype=float)

    def _index(self, t: float) -> int:
        return bisect.bisect_right(self.times, t + 1e-12) - 1

    def target(self, t: float) -> tuple[float, float]:
        return self.points[self._index(t)]

    def targets(self, t: np.ndarray) -> np.ndarray:
        idx = np.searchsorted(self.times, np.asarray(t, dtype=float) + 1e-12, side="right") - 1
        return self._array[np.clip(idx, 0, len(self.points) - 1)]

    def is_final(self, t: float) -> bool:
        return self._index(t) == len(self.points) - 1


class Figure8:
    """Gerono lemniscate: p*(t) = centre + (A sin(w t), B sin(2 w t))."""

    def __init__(self, ax: float, ay: float, rate: float, centre: tuple[float, float]):
        self.ax, self.ay, self.rate = ax, ay, rate
        self.cx, self.cy = centre

    def target(self, t: float) -> tuple[float, float]:
        a = self.rate * t
        return self.cx + self.ax * math.sin(a), self.cy + self.ay * math.sin(2.0 * a)

    def targets(self, t: np.ndarray) -> np.ndarray:
        a = self.rate * np.asarray(t, dtype=float)
        return np.stack([self.cx + self.ax * np.sin(a), self.cy + self.ay * np.sin(2.0 * a)], -1)

    def is_final(self, t: float) -> bool:
        return False


class Square:
    """Constant speed around a square, clockwise on screen from its top-left corner."""

    def __init__(self, side: float, speed: float, centre: tuple[float, float]):
        self.side, self.speed = side, speed
        self.cx, self.cy = centre
        h = side / 2.0
        self._corners = np.array([[-h, -h], [h, -h], [h, h], [-h, h], [-h, -h]]) + [self.cx, self.cy]

    def targets(self, t: np.ndarray) -> np.ndarray:
        s = np.mod(self.speed * np.asarray(t, dtype=float), 4.0 * self.side) / self.side
        k = np.minimum(np.floor(s).astype(int), 3)
        frac = (s - k)[..., None]
        return self._corners[k] + frac * (self._corners[k + 1] - self._corners[k])

    def target(self, t: float) -> tuple[float, float]:
        x, y = self.targets(np.asarray(t))
        return float(x), float(y)

    def is_final(self, t: float) -> bool:
        return False


def make_scenario(p: ScenarioParams) -> Scenario:
    """The scenario a preset's [scenario] table describes."""
    if p.kind == "circle":
        c = p.circle
        return Circle(c.radius_px, c.rate_rad_s, c.centre_px, c.phase_rad)
    if p.kind == "steps":
        w = p.steps.waypoints
        return Steps([x.t_s for x in w], [(x.x_px, x.y_px) for x in w])
    if p.kind == "figure8":
        f = p.figure8
        return Figure8(f.amplitude_x_px, f.amplitude_y_px, f.rate_rad_s, f.centre_px)
    s = p.square
    return Square(s.side_px, s.speed_px_s, s.centre_px)
