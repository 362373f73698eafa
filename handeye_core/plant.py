"""The hand: dW/dt = U through a first-order velocity lag and a speed limit.

In ``point`` kinematics the hand is a point integrating its velocity (the paper's eq. 2). In ``arm``
kinematics the same Cartesian velocity is sent to the UR5 by resolved-rate control (damped least
squares, joint speed limits, joint limits), so reach and singularities become real disturbances.
"""

from __future__ import annotations

import math

import numpy as np

from .arm import Arm
from .params import ArmParams, RobotParams

AXIS_INDEX = {"x": 0, "y": 1, "z": 2}


class Plant:
    """Hand position W (mm) and velocity v (mm/s) in the world; advances by explicit Euler."""

    def __init__(self, robot: RobotParams, arm: ArmParams, dt: float, start_mm: np.ndarray):
        self.W = [float(c) for c in start_mm]
        self.v = [0.0, 0.0, 0.0]
        self.q: np.ndarray | None = None  # joint angles, rad (arm kinematics only)
        self._arm = None
        self.set_params(robot, arm, dt)

    def set_params(self, robot: RobotParams, arm: ArmParams, dt: float) -> None:
        """Use new settings from the next step on; the state carries over.

        Switching to arm kinematics places the arm on the current hand position by IK.
        """
        self.robot, self.arm_params, self.dt = robot, arm, dt
        self.ix, self.iy = AXIS_INDEX[robot.axis_map[0]], AXIS_INDEX[robot.axis_map[1]]
        tau = robot.lag_tau_s
        # Exact zero-order-hold discretisation of tau dv/dt = u - v.
        self._lag = 1.0 if tau == 0.0 else -math.expm1(-dt / tau)
        self._limit = robot.speed_limit_mm_s
        if robot.kinematics == "point":
            self._arm, self.q = None, None
            return
        self._arm = Arm.from_params(arm)
        if self.q is None:
            q, _ = self._arm.solve(np.asarray(self.W), np.radians(np.asarray(arm.home_deg)))
            self.q = q
            self.W = [float(c) for c in self._arm.hand_mm(q)]

    def command(self, u_x: float, u_y: float) -> tuple[float, float, float]:
        """The 3D velocity command (mm/s) for the two controller outputs."""
        u = [0.0, 0.0, 0.0]
        u[self.ix] = u_x
        u[self.iy] = u_y
        return u[0], u[1], u[2]

    def advance(self, u_x: float, u_y: float, n: int) -> None:
        """Hold the two controller outputs (mm/s, on their mapped robot axes) for n steps of dt."""
        dt, lag, limit = self.dt, self._lag, self._limit
        vx, vy, vz = self.v
        ux, uy, uz = self.command(u_x, u_y)
        wx, wy, wz = self.W
        for _ in range(n):
            vx += lag * (ux - vx)
            vy += lag * (uy - vy)
            vz += lag * (uz - vz)
            if limit > 0.0:
                speed = math.sqrt(vx * vx + vy * vy + vz * vz)
                if speed > limit:
                    k = limit / speed
                    vx, vy, vz = vx * k, vy * k, vz * k
            if self._arm is None:
                wx += vx * dt
                wy += vy * dt
                wz += vz * dt
            else:
                self.q = self._arm.rate_step(self.q, np.array([vx, vy, vz]), dt)
                wx, wy, wz = (float(c) for c in self._arm.hand_mm(self.q))
        self.v = [vx, vy, vz]
        self.W = [wx, wy, wz]
