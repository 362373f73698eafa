"""The hand on its own: dW/dt = U through a first-order velocity lag and a speed limit.

In ``point`` kinematics the hand is a point integrating its velocity (the paper's eq. 2). In
``arm`` kinematics the same Cartesian velocity is sent to the UR5 by resolved-rate control (damped
least squares, joint speed limits, joint limits), so reach and singularities become real
disturbances. The motion itself is written once, in kernel.hand_advance; :class:`Plant` drives it
for one hand outside a closed loop (tests, tools).
"""

from __future__ import annotations

import math

import numpy as np

from . import kernel as K
from .events import N_EV, pack
from .members import pack_hand
from .params import AXIS_INDEX, ArmParams, Preset, RobotParams

__all__ = ["AXIS_INDEX", "Plant", "motion_plane_normal"]


def motion_plane_normal(robot: RobotParams) -> np.ndarray:
    """Unit normal (world) of the plane the hand moves in: the robot axis neither image axis
    drives (robot.axis_map). The command on it is zero, so its velocity stays zero through the lag
    and the speed limit: a point hand never leaves the plane of its start; the arm's damped
    resolved rate keeps it there up to the damping."""
    n = np.zeros(3)
    free = ({0, 1, 2} - {AXIS_INDEX[a] for a in robot.axis_map}).pop()
    n[free] = 1.0
    return n


class Plant:
    """Hand position W (mm) and velocity v (mm/s) in the world; advances by explicit Euler."""

    def __init__(self, robot: RobotParams, arm: ArmParams, dt: float, start_mm: np.ndarray):
        self._pf = np.zeros(K.N_PF)
        self._pi = np.zeros(K.N_PI, dtype=np.int64)
        self._s = np.zeros(K.N_S)
        self._s[K.S_W:K.S_W + 3] = start_mm
        self._arm = None
        self.set_params(robot, arm, dt)

    def set_params(self, robot: RobotParams, arm: ArmParams, dt: float) -> None:
        """Use new settings from the next step on; the state carries over.

        Switching to arm kinematics places the arm on the current hand position by IK.
        """
        self._arm = pack_hand(self._pf, self._pi, self._s, robot, arm, dt)

    @property
    def W(self) -> list[float]:
        return self._s[K.S_W:K.S_W + 3].tolist()

    @property
    def v(self) -> list[float]:
        return self._s[K.S_V:K.S_V + 3].tolist()

    @property
    def q(self) -> np.ndarray | None:
        return None if self._arm is None else self._s[K.S_Q:K.S_Q + 6].copy()

    def set_events(self, preset: Preset) -> None:
        """Move by the hand's [[disturbance]] events of ``preset`` (events.hand_at: the input
        velocities and plant gains) in :meth:`advance` from now on, at the time it is given."""
        self._pi[K.PI_NEV] = pack(self._pf[K.PF_EV:K.PF_EV + N_EV], preset)

    def advance(self, u_x: float, u_y: float, n: int, t_s: float = -math.inf) -> None:
        """Hold the two controller outputs (mm/s, on their mapped robot axes) for n steps of dt;
        t_s is the run's time at the first step (s), that of the events in force (set_events;
        -inf: before the run, none)."""
        self._s[K.S_T] = t_s
        K.hand_step(self._pf, self._pi, self._s, float(u_x), float(u_y), int(n))
