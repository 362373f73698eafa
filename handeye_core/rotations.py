"""Rotation matrices, quaternions and rotation vectors in plain numpy, in scipy's conventions.

Only what a run needs at start (the camera's pose from Euler angles, the arm's base, the IK's
orientation error). Importing ``scipy.spatial.transform`` costs about 0.3 s, a fifth of a warm
``handeye-dashboard run``; Euler angles *from* a matrix (dragging the camera, the robustness study)
still use scipy, imported where they are computed. tests/test_rotations.py checks every function
against ``scipy.spatial.transform.Rotation``.

Conventions (as scipy's ``Rotation``): an Euler sequence of upper case axes is intrinsic
(``"ZYX"``: R = Rz(a) Ry(b) Rx(c)), of lower case axes extrinsic (``"xyz"``: R = Rz(c) Ry(b) Rx(a));
quaternions are scalar last, (x, y, z, w).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

_AXES = {"x": 0, "y": 1, "z": 2}


def axis_rotation(axis: int, angle_rad: float) -> np.ndarray:
    """3x3 rotation by ``angle_rad`` about world axis 0 (x), 1 (y) or 2 (z)."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    i, j = (axis + 1) % 3, (axis + 2) % 3
    R = np.eye(3)
    R[i, i], R[i, j], R[j, i], R[j, j] = c, -s, s, c
    return R


def from_euler(seq: str, angles_deg: Sequence[float]) -> np.ndarray:
    """3x3 rotation matrix of Euler angles in degrees (scipy's ``from_euler(seq, a, degrees=True)``).

    ``seq``: one to three axes, all upper case (intrinsic) or all lower case (extrinsic), no axis
    twice in a row.
    """
    angles = np.atleast_1d(np.asarray(angles_deg, dtype=float))
    low = seq.lower()
    if not (1 <= len(seq) <= 3 and (seq.isupper() or seq.islower()) and set(low) <= set(_AXES)
            and all(a != b for a, b in zip(low, low[1:]))):
        raise ValueError(f"Euler sequence {seq!r}: one to three of x, y, z, all upper case "
                         "(intrinsic) or all lower case (extrinsic), no axis twice in a row")
    if angles.shape != (len(seq),):
        raise ValueError(f"Euler sequence {seq!r} takes {len(seq)} angles, got {angles.tolist()}")
    R = np.eye(3)
    for axis, angle in zip(low, angles):
        step = axis_rotation(_AXES[axis], math.radians(float(angle)))
        # intrinsic: each turn is about the already turned axes (right product); extrinsic: about
        # the fixed world axes (left product)
        R = R @ step if seq.isupper() else step @ R
    return R


def quat_from_matrix(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (x, y, z, w) of a 3x3 rotation matrix (Shepperd's method: the numerically
    largest of the four components is computed first, then the others from it)."""
    R = np.asarray(R, dtype=float)
    if R.shape != (3, 3):
        raise ValueError(f"a rotation matrix is 3x3, got shape {R.shape}")
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    diag = (R[0, 0], R[1, 1], R[2, 2])
    q = np.empty(4)
    i = int(np.argmax(diag))
    if tr >= diag[i]:
        q[0] = R[2, 1] - R[1, 2]
        q[1] = R[0, 2] - R[2, 0]
        q[2] = R[1, 0] - R[0, 1]
        q[3] = 1.0 + tr
    else:
        j, k = (i + 1) % 3, (i + 2) % 3
        q[i] = 1.0 - tr + 2.0 * R[i, i]
        q[j] = R[j, i] + R[i, j]
        q[k] = R[k, i] + R[i, k]
        q[3] = R[k, j] - R[j, k]
    return q / np.linalg.norm(q)


def matrix_from_quat(q: Sequence[float]) -> np.ndarray:
    """3x3 rotation matrix of a quaternion (x, y, z, w); it need not be of unit norm."""
    x, y, z, w = np.asarray(q, dtype=float) / np.linalg.norm(q)
    return np.array([
        [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - z * w), 2.0 * (x * z + y * w)],
        [2.0 * (x * y + z * w), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - x * w)],
        [2.0 * (x * z - y * w), 2.0 * (y * z + x * w), 1.0 - 2.0 * (x * x + y * y)],
    ])


def rotvec_from_matrix(R: np.ndarray) -> np.ndarray:
    """Rotation vector (axis times angle in rad, angle in [0, pi]) of a 3x3 rotation matrix."""
    q = quat_from_matrix(R)
    if q[3] < 0.0:  # the same rotation; this sign gives the angle in [0, pi]
        q = -q
    v = q[:3]
    n = float(np.linalg.norm(v))
    if n == 0.0:
        return np.zeros(3)
    return v * (2.0 * math.atan2(n, q[3]) / n)  # atan2(n, w) / n stays accurate as n -> 0
