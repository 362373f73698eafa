"""The built-in UR5 arm: standard-DH kinematics, damped-least-squares IK and resolved-rate steps.

Module-level functions work in the arm's own base frame in **metres** and **radians**; the
:class:`Arm` class places the arm in the world frame and works in **millimetres** (the unit of the
rest of ``handeye_core``).

Kinematic model: the published UR5 *standard* Denavit-Hartenberg parameters, with link transform
``A_i = Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i)`` and ``theta_i = q_i`` (no joint offsets). At
``q = 0`` the arm is fully stretched along the base's -x axis and the flange sits at
(-0.81725, -0.19145, -0.005491) m.

Pure numpy (rotations from :mod:`handeye_core.rotations`); no state beyond
the immutable placement stored in an :class:`Arm`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from .params import ArmParams
from .rotations import from_euler, rotvec_from_matrix

__all__ = [
    "UR5_A_M",
    "UR5_D_M",
    "UR5_ALPHA_RAD",
    "UR5_COS_ALPHA",
    "UR5_SIN_ALPHA",
    "JOINT_LIMITS_RAD",
    "UR5_REACH_MM",
    "fk_frames",
    "fk",
    "jacobian",
    "ik_position",
    "ik_pose",
    "Arm",
]

UR5_A_M: np.ndarray = np.array([0.0, -0.425, -0.39225, 0.0, 0.0, 0.0])
"""DH link lengths a_i [m]."""
UR5_D_M: np.ndarray = np.array([0.089159, 0.0, 0.0, 0.10915, 0.09465, 0.0823])
"""DH link offsets d_i [m]."""
UR5_ALPHA_RAD: np.ndarray = np.array([math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0])
"""DH link twists alpha_i [rad]."""
JOINT_LIMITS_RAD: np.ndarray = np.tile([-2.0 * math.pi, 2.0 * math.pi], (6, 1))
"""Joint position limits [rad], shape (6, 2): column 0 lower, column 1 upper (UR5: +-360 deg)."""
UR5_REACH_MM: float = 850.0
"""Published UR5 reach [mm] (distance from the shoulder the flange can get to)."""

#: cos/sin of the twists with the round-off of cos(pi/2) snapped to exact 0 (the kernel's too).
UR5_COS_ALPHA = np.where(np.abs(np.cos(UR5_ALPHA_RAD)) < 1e-12, 0.0, np.cos(UR5_ALPHA_RAD))
UR5_SIN_ALPHA = np.where(np.abs(np.sin(UR5_ALPHA_RAD)) < 1e-12, 0.0, np.sin(UR5_ALPHA_RAD))
for _const in (UR5_A_M, UR5_D_M, UR5_ALPHA_RAD, JOINT_LIMITS_RAD, UR5_COS_ALPHA, UR5_SIN_ALPHA):
    _const.setflags(write=False)
_Q_LO = np.ascontiguousarray(JOINT_LIMITS_RAD[:, 0])
_Q_HI = np.ascontiguousarray(JOINT_LIMITS_RAD[:, 1])
_EYE4 = np.eye(4)
_EYE4.setflags(write=False)
_IK_MAX_STEP_RAD = 0.5  # largest joint-space step (norm) of one IK iteration [rad]
_REACH_MARGIN_MM = 50.0  # taken off the published reach to keep clear of the stretched singularity
_MIN_REACH_MM = 150.0  # conservative inner limit: closer to the shoulder the arm folds onto itself
_AXIS_MARGIN_MM = 25.0  # added to the unreachable cylinder about the base z axis


def _as_q(q: Sequence[float] | np.ndarray) -> np.ndarray:
    qa = np.asarray(q, dtype=float)
    if qa.shape != (6,) or not np.isfinite(qa).all():
        raise ValueError(f"joint vector must be 6 finite angles, got {qa!r}")
    return qa


def _check_ik_args(damping: float, tol: float, max_iter: int) -> None:
    if not (math.isfinite(damping) and damping > 0):
        raise ValueError(f"damping must be > 0, got {damping}")
    if not (math.isfinite(tol) and tol > 0):
        raise ValueError(f"tolerance must be > 0, got {tol}")
    if max_iter < 0:
        raise ValueError(f"max_iter must be >= 0, got {max_iter}")


def _link_transforms(q: np.ndarray) -> np.ndarray:
    """The six standard-DH link transforms A_i(q_i), shape (6, 4, 4), translations in metres."""
    ct = np.cos(q)
    st = np.sin(q)
    A = np.zeros((6, 4, 4))
    A[:, 0, 0] = ct
    A[:, 0, 1] = -st * UR5_COS_ALPHA
    A[:, 0, 2] = st * UR5_SIN_ALPHA
    A[:, 0, 3] = UR5_A_M * ct
    A[:, 1, 0] = st
    A[:, 1, 1] = ct * UR5_COS_ALPHA
    A[:, 1, 2] = -ct * UR5_SIN_ALPHA
    A[:, 1, 3] = UR5_A_M * st
    A[:, 2, 1] = UR5_SIN_ALPHA
    A[:, 2, 2] = UR5_COS_ALPHA
    A[:, 2, 3] = UR5_D_M
    A[:, 3, 3] = 1.0
    return A


def _chain(q: np.ndarray) -> np.ndarray:
    """Cumulative products base -> frame i of the link transforms, shape (7, 4, 4) [m]."""
    A = _link_transforms(q)
    frames = np.empty((7, 4, 4))
    frames[0] = _EYE4
    frames[1] = A[0]
    for i in range(1, 6):
        np.matmul(frames[i], A[i], out=frames[i + 1])
    return frames


def _solve_spd3(M: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Solve M x = v for a well-conditioned 3x3 M by the adjugate (cheaper than np.linalg.solve)."""
    (a, b, c), (d, e, f), (g, h, i) = M.tolist()
    x, y, z = v.tolist()
    c00, c01, c02 = e * i - f * h, f * g - d * i, d * h - e * g
    det = a * c00 + b * c01 + c * c02
    return np.array([
        c00 * x + (c * h - b * i) * y + (b * f - c * e) * z,
        c01 * x + (a * i - c * g) * y + (c * d - a * f) * z,
        c02 * x + (b * g - a * h) * y + (a * e - b * d) * z,
    ]) / det


def _linear_jacobian(frames: np.ndarray) -> np.ndarray:
    """Linear rows of the geometric Jacobian, z_{i-1} x (p_e - o_{i-1}), shape (3, 6) [m/rad]."""
    z = frames[:6, :3, 2]
    r = frames[6, :3, 3] - frames[:6, :3, 3]
    # Hand-written cross product: np.cross is several times slower on arrays this small.
    Jv = np.empty((3, 6))
    Jv[0] = z[:, 1] * r[:, 2] - z[:, 2] * r[:, 1]
    Jv[1] = z[:, 2] * r[:, 0] - z[:, 0] * r[:, 2]
    Jv[2] = z[:, 0] * r[:, 1] - z[:, 1] * r[:, 0]
    return Jv


def fk_frames(q: Sequence[float] | np.ndarray) -> np.ndarray:
    """All DH frames for joint angles ``q`` [rad], shape (7, 4, 4), in the base frame [m].

    Index 0 is the base frame (identity), index i = 1..6 is DH frame i (the frame after joint i's
    link transform); index 6 is the flange.
    """
    return _chain(_as_q(q))


def fk(q: Sequence[float] | np.ndarray) -> np.ndarray:
    """Flange pose for joint angles ``q`` [rad]: (4, 4) homogeneous transform, base frame [m]."""
    return _chain(_as_q(q))[6]


def jacobian(q: Sequence[float] | np.ndarray) -> np.ndarray:
    """Geometric Jacobian at ``q`` [rad], shape (6, 6), in the base frame.

    Rows 0-2: linear velocity of the flange origin [m/rad]; rows 3-5: angular velocity of the
    flange [rad/rad]. Column i is joint i+1 (revolute about z of DH frame i).
    """
    frames = _chain(_as_q(q))
    J = np.empty((6, 6))
    J[:3] = _linear_jacobian(frames)
    J[3:] = frames[:6, :3, 2].T
    return J


def _dls_step(J: np.ndarray, e: np.ndarray, damping: float) -> np.ndarray:
    """Damped-least-squares step J^T (J J^T + damping^2 I)^-1 e."""
    m = J.shape[0]
    return J.T @ np.linalg.solve(J @ J.T + (damping * damping) * np.eye(m), e)


def _limit_step(dq: np.ndarray, max_norm: float) -> np.ndarray:
    n = float(np.linalg.norm(dq))
    return dq * (max_norm / n) if n > max_norm else dq


def ik_position(
    target_m: Sequence[float] | np.ndarray,
    q0: Sequence[float] | np.ndarray,
    *,
    damping: float = 0.05,
    tol_m: float = 1e-6,
    max_iter: int = 200,
) -> tuple[np.ndarray, bool]:
    """Joint angles [rad] putting the flange origin at ``target_m`` (base frame, metres).

    Damped least squares on the 3 position DOF only (orientation is left free), starting from
    ``q0`` [rad]. The damping [m] of each iteration is ``min(damping, |error|)``
    (Levenberg-Marquardt style: robust far from the target and near singularities, quadratic
    convergence close to it); each step is capped at 0.5 rad (norm) and clipped to
    :data:`JOINT_LIMITS_RAD`. Returns ``(q, converged)``; ``converged`` is True when the position
    error norm is below ``tol_m`` [m]. If not converged, ``q`` is the last iterate.
    """
    _check_ik_args(damping, tol_m, max_iter)
    target = np.asarray(target_m, dtype=float).reshape(3)
    if not np.all(np.isfinite(target)):
        raise ValueError(f"target must be finite, got {target}")
    q = np.clip(_as_q(q0), _Q_LO, _Q_HI)
    for _ in range(max_iter + 1):
        frames = _chain(q)
        e = target - frames[6, :3, 3]
        err = float(np.linalg.norm(e))
        if err < tol_m:
            return q, True
        lam = min(damping, err)  # Levenberg-Marquardt-style: damping shrinks with the error
        dq = _limit_step(_dls_step(_linear_jacobian(frames), e, lam), _IK_MAX_STEP_RAD)
        q = np.clip(q + dq, _Q_LO, _Q_HI)
    return q, False


def ik_pose(
    target_T: np.ndarray,
    q0: Sequence[float] | np.ndarray,
    *,
    damping: float = 0.05,
    tol: float = 1e-6,
    max_iter: int = 300,
) -> tuple[np.ndarray, bool]:
    """Joint angles [rad] putting the flange at pose ``target_T`` (4x4, base frame, metres).

    Damped least squares on the full 6-DOF error: position error [m] stacked with the orientation
    error ``rotvec(R_target R^T)`` [rad] (both in the base frame, matching :func:`jacobian`),
    starting from ``q0`` [rad]. The damping of each iteration is ``min(damping, |error|)`` as in
    :func:`ik_position`; each step is capped at 0.5 rad (norm) and clipped to
    :data:`JOINT_LIMITS_RAD`. Returns ``(q, converged)``; ``converged`` is True when both the
    position error norm [m] and the rotation error angle [rad] are below ``tol``.
    """
    _check_ik_args(damping, tol, max_iter)
    T = np.asarray(target_T, dtype=float)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise ValueError("target_T must be a finite 4x4 homogeneous transform")
    p_target = T[:3, 3]
    R_target = T[:3, :3]
    q = np.clip(_as_q(q0), _Q_LO, _Q_HI)
    e = np.empty(6)
    J = np.empty((6, 6))
    for _ in range(max_iter + 1):
        frames = _chain(q)
        e[:3] = p_target - frames[6, :3, 3]
        e[3:] = rotvec_from_matrix(R_target @ frames[6, :3, :3].T)
        if float(np.linalg.norm(e[:3])) < tol and float(np.linalg.norm(e[3:])) < tol:
            return q, True
        J[:3] = _linear_jacobian(frames)
        J[3:] = frames[:6, :3, 2].T
        lam = min(damping, float(np.linalg.norm(e)))  # damping shrinks with the error
        dq = _limit_step(_dls_step(J, e, lam), _IK_MAX_STEP_RAD)
        q = np.clip(q + dq, _Q_LO, _Q_HI)
    return q, False


class Arm:
    """The UR5 placed in the world frame; positions in millimetres, angles in radians.

    ``base_position_mm`` is the base origin in the world [mm]; ``base_rpy_deg`` the base
    orientation as extrinsic x-y-z (roll, pitch, yaw) angles [deg], i.e.
    ``R_base = Rz(yaw) Ry(pitch) Rx(roll)``; ``joint_speed_limit_deg_s`` caps every joint's speed
    [deg/s]; ``damping`` is the damped-least-squares damping [m] (used as ``damping * 1000`` mm in
    the millimetre resolved-rate step).
    """

    def __init__(
        self,
        base_position_mm: Sequence[float] = (0.0, 0.0, 0.0),
        base_rpy_deg: Sequence[float] = (0.0, 0.0, 0.0),
        joint_speed_limit_deg_s: float = 180.0,
        damping: float = 0.05,
    ) -> None:
        p = np.array(base_position_mm, dtype=float).reshape(3)
        rpy = np.array(base_rpy_deg, dtype=float).reshape(3)
        if not (np.all(np.isfinite(p)) and np.all(np.isfinite(rpy))):
            raise ValueError("base pose must be finite")
        if not (math.isfinite(joint_speed_limit_deg_s) and joint_speed_limit_deg_s > 0):
            raise ValueError(f"joint_speed_limit_deg_s must be > 0, got {joint_speed_limit_deg_s}")
        if not (math.isfinite(damping) and damping > 0):
            raise ValueError(f"damping must be > 0, got {damping}")
        self.base_position_mm: np.ndarray = p
        self.base_rpy_deg: np.ndarray = rpy
        # World-from-base rotation (3, 3).
        self.base_rotation: np.ndarray = from_euler("xyz", rpy)
        self.joint_speed_limit_rad_s: float = math.radians(joint_speed_limit_deg_s)
        self.damping: float = float(damping)  # DLS damping [m]
        self.damping_mm: float = 1000.0 * self.damping  # the same in the mm rate step [mm]
        for arr in (self.base_position_mm, self.base_rpy_deg, self.base_rotation):
            arr.setflags(write=False)
        self._damping_mm2_eye = (self.damping_mm**2) * np.eye(3)
        self._jac_scale = 1000.0 * self.base_rotation  # base m -> world mm

    @classmethod
    def from_params(cls, p: ArmParams) -> Arm:
        """The arm a preset's [arm] table describes."""
        return cls(p.base_position_mm, p.base_rpy_deg, p.joint_speed_limit_deg_s, p.damping)

    # -- geometry -------------------------------------------------------------------------------

    @property
    def shoulder_mm(self) -> np.ndarray:
        """World position [mm] of the shoulder (DH frame 1 origin, on joint 2's axis)."""
        shoulder_base_mm = np.array([0.0, 0.0, 1000.0 * UR5_D_M[0]])
        return self.base_rotation @ shoulder_base_mm + self.base_position_mm

    @property
    def reach_mm(self) -> float:
        """Conservative reach radius from the shoulder [mm]: the published 850 mm minus 50 mm."""
        return UR5_REACH_MM - _REACH_MARGIN_MM

    @property
    def min_reach_mm(self) -> float:
        """Conservative inner radius [mm] around the shoulder; closer points count unreachable."""
        return _MIN_REACH_MM

    @property
    def axis_clearance_mm(self) -> float:
        """Radius [mm] of the cylinder about the base z axis that counts as unreachable.

        The flange always stays at least ``d4 - d6`` = 26.85 mm sideways of the base axis (the
        shoulder/wrist offsets), so points closer to that axis cannot be reached; plus 25 mm margin.
        """
        return 1000.0 * (UR5_D_M[3] - UR5_D_M[5]) + _AXIS_MARGIN_MM

    def reachable(self, point_world_mm: Sequence[float] | np.ndarray) -> bool:
        """True if the flange can conservatively be put at ``point_world_mm`` [mm] (position only).

        Requires ``min_reach_mm <= |point - shoulder| <= reach_mm`` and a distance of at least
        ``axis_clearance_mm`` from the base z axis. It ignores self-collision and is a quick
        feasibility test, not a guarantee that :meth:`solve` converges from every start.
        """
        p = np.asarray(point_world_mm, dtype=float).reshape(3)
        dist = float(np.linalg.norm(p - self.shoulder_mm))
        p_base = self.base_rotation.T @ (p - self.base_position_mm)
        off_axis = math.hypot(float(p_base[0]), float(p_base[1]))
        return self.min_reach_mm <= dist <= self.reach_mm and off_axis >= self.axis_clearance_mm

    # -- kinematics in the world ----------------------------------------------------------------

    def hand_mm(self, q: Sequence[float] | np.ndarray) -> np.ndarray:
        """Flange origin in the world [mm], shape (3,), for joint angles ``q`` [rad]."""
        return self._jac_scale @ _chain(_as_q(q))[6, :3, 3] + self.base_position_mm

    def frames_world_mm(self, q: Sequence[float] | np.ndarray) -> np.ndarray:
        """All 7 frames (base, joints 1..6; last = flange) in the world, shape (7, 4, 4).

        Rotation blocks are world-from-frame; translations are world positions in mm.
        """
        frames = _chain(_as_q(q))
        out = np.zeros((7, 4, 4))
        out[:, :3, :3] = self.base_rotation @ frames[:, :3, :3]
        out[:, :3, 3] = frames[:, :3, 3] @ self._jac_scale.T + self.base_position_mm
        out[:, 3, 3] = 1.0
        return out

    def position_jacobian_mm(self, q: Sequence[float] | np.ndarray) -> np.ndarray:
        """d(hand_mm)/dq in the world frame, shape (3, 6) [mm/rad]."""
        return self._jac_scale @ _linear_jacobian(_chain(_as_q(q)))

    def solve(
        self, hand_world_mm: Sequence[float] | np.ndarray, q0: Sequence[float] | np.ndarray
    ) -> tuple[np.ndarray, bool]:
        """Joint angles [rad] putting the flange at ``hand_world_mm`` [mm], starting from ``q0``.

        Position-only DLS IK (:func:`ik_position`, tolerance 1e-6 m = 1e-3 mm) with this arm's
        damping. Returns ``(q, converged)``.
        """
        h = np.asarray(hand_world_mm, dtype=float).reshape(3)
        target_m = self.base_rotation.T @ (h - self.base_position_mm) / 1000.0
        return ik_position(target_m, q0, damping=self.damping)

    def rate_step(
        self,
        q: Sequence[float] | np.ndarray,
        v_world_mm_s: Sequence[float] | np.ndarray,
        dt_s: float,
    ) -> np.ndarray:
        """One resolved-rate step: the joint angles [rad] after ``dt_s`` [s] of hand velocity
        ``v_world_mm_s`` [mm/s, world frame].

        ``qdot = J^T (J J^T + damping_mm^2 I)^-1 v`` with the (3, 6) world position Jacobian
        [mm/rad]; ``qdot`` is then scaled uniformly (direction kept) so that no joint exceeds
        ``joint_speed_limit_rad_s``, and ``q + qdot dt`` is clipped to :data:`JOINT_LIMITS_RAD`.
        """
        qa = _as_q(q)
        v = np.asarray(v_world_mm_s, dtype=float).reshape(3)
        if not (np.isfinite(v).all() and math.isfinite(dt_s) and dt_s >= 0.0):
            raise ValueError("rate_step needs a finite velocity and a finite dt_s >= 0")
        J = self._jac_scale @ _linear_jacobian(_chain(qa))
        # J J^T + damping_mm^2 I is symmetric positive definite with eigenvalues >= damping_mm^2.
        qdot = J.T @ _solve_spd3(J @ J.T + self._damping_mm2_eye, v)
        peak = float(np.max(np.abs(qdot)))
        if peak > self.joint_speed_limit_rad_s:
            qdot *= self.joint_speed_limit_rad_s / peak
        return np.minimum(np.maximum(qa + qdot * dt_s, _Q_LO), _Q_HI)

    def __repr__(self) -> str:
        return (f"Arm(base_position_mm={tuple(self.base_position_mm.tolist())}, "
                f"base_rpy_deg={tuple(self.base_rpy_deg.tolist())}, "
                f"joint_speed_limit_deg_s={math.degrees(self.joint_speed_limit_rad_s):g}, "
                f"damping={self.damping:g})")
