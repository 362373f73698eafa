"""Target trajectories in the image: the paper's circle and step task, a figure eight, a square.

The trajectories themselves are written once, in the kernel (kernel.target); this module
packs a preset's [scenario] table into the kernel's constants (:func:`pack`) and offers a
:class:`Scenario` to evaluate one outside a run (tests, drawing):
- circle: p* = centre + radius (sin(w t + phase), cos(w t + phase)) (paper eq. 14);
- steps: still targets that jump at given times; final once the last one is shown;
- figure8: Gerono lemniscate, p* = centre + (A sin(w t), B sin(2 w t));
- square: constant speed around a square, clockwise on screen from its top-left corner;
- sine: p* = centre + A sin(2 pi f t + phase) along one image axis, the other still (the input of
  a frequency response, frequency.py).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from . import kernel as K
from .interpret import python_twin
from .params import SCENARIO_KINDS, ScenarioParams
from .scenario_kinds import facts

# Outside a run a target is evaluated a few hundred times at most (a drawn path, the rig's
# frames): the kernel's rule interpreted (interpret.py, the same bits) costs microseconds a call,
# where compiling it would cost a second (and loading it from the cache half a second) first.
_TARGET = python_twin(K.target)

#: The kernel's id of every scenario kind (kernel.SCEN_<KIND>), derived from the one list.
KINDS: dict[str, int] = {kind: getattr(K, f"SCEN_{kind.upper()}") for kind in SCENARIO_KINDS}


def _circle(sc: ScenarioParams) -> list[float]:
    c = sc.circle
    return [c.radius_px, c.rate_rad_s, c.centre_px[0], c.centre_px[1], c.phase_rad]


def _figure8(sc: ScenarioParams) -> list[float]:
    f = sc.figure8
    return [f.amplitude_x_px, f.amplitude_y_px, f.rate_rad_s, f.centre_px[0], f.centre_px[1]]


def _sine(sc: ScenarioParams) -> list[float]:
    n = sc.sine
    return [n.amplitude_px, 2.0 * math.pi * n.frequency_hz, n.centre_px[0], n.centre_px[1],
            n.phase_rad, 0.0 if n.axis == "x" else 1.0]


def _square(sc: ScenarioParams) -> list[float]:
    q = sc.square
    return [q.side_px, q.speed_px_s, q.side_px / 2.0, q.centre_px[0], q.centre_px[1]]


def _steps(sc: ScenarioParams) -> list[float]:
    return []  # its waypoints go in their own array (pack)


#: The floats of every kind, registered once; a kind of the table without its floats fails here.
FLOATS: dict[str, Callable[[ScenarioParams], list[float]]] = {
    "circle": _circle, "steps": _steps, "figure8": _figure8, "square": _square, "sine": _sine}
assert tuple(FLOATS) == SCENARIO_KINDS, "every scenario kind has its floats, in table order"


def scenario_floats(sc: ScenarioParams) -> list[float]:
    """The 10 scenario floats of kernel.target (steps: none, its waypoints go apart);
    ValueError for a kind that is not in the table."""
    out = FLOATS[facts(sc.kind).kind](sc)
    return out + [0.0] * (10 - len(out))


def pack(sc: ScenarioParams, pf: np.ndarray, pi: np.ndarray, wp: np.ndarray) -> None:
    """Write the scenario's constants into one member's rows (wp: (>= waypoints, 3))."""
    pf[K.PF_SCEN:K.PF_SCEN + 10] = scenario_floats(sc)
    pi[K.PI_SCEN] = KINDS[sc.kind]
    pf[K.PF_REACH] = sc.steps.reach_px if facts(sc.kind).reaches else 0.0
    w = sc.steps.waypoints
    wp[:len(w)] = [(x.t_s, x.x_px, x.y_px) for x in w]
    pi[K.PI_NWP] = len(w)


class Scenario:
    """One target trajectory, evaluated by the kernel's rule (kernel.target, interpreted)."""

    def __init__(self, p: ScenarioParams):
        self._pf = np.zeros(K.N_PF)
        self._pi = np.zeros(K.N_PI, dtype=np.int64)
        self._wp = np.zeros((len(p.steps.waypoints), 3))
        pack(p, self._pf, self._pi, self._wp)

    def target(self, t: float) -> tuple[float, float]:
        """p*(t), px."""
        x, y, _ = _TARGET(self._pf, self._pi, self._wp, float(t))
        return float(x), float(y)

    def targets(self, t: np.ndarray) -> np.ndarray:
        """p*(t) for an array of times, (..., 2) px."""
        t = np.asarray(t, dtype=float)
        return np.array([self.target(v) for v in t.ravel()]).reshape(*t.shape, 2)

    def is_final(self, t: float) -> bool:
        """True once the target is in its final state (a step task can then stop on reach)."""
        return bool(_TARGET(self._pf, self._pi, self._wp, float(t))[2])


def make_scenario(p: ScenarioParams) -> Scenario:
    """The scenario a preset's [scenario] table describes."""
    return Scenario(p)
