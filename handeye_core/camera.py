"""Pinhole camera fixed in the world: pose from Euler angles, projection and image Jacobian.

Image coordinates are pixels with the origin at the image centre, x to the right and y down (the
OpenCV convention with cx = cy = 0). The world (robot base) frame is in millimetres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .camera_params import CameraParams
from .rotations import from_euler

#: A point is in front of the camera when its depth (camera z) is above this, mm: every loop's
#: "the camera sees the hand" rule and image mode's render (a smaller depth would blow up the
#: projection x / z).
IN_FRONT_MM = 1e-6


def rotation_from_euler(seq: str, angles_deg: tuple[float, float, float]) -> np.ndarray:
    """3x3 rotation matrix of an Euler sequence (scipy convention: upper case = intrinsic)."""
    return from_euler(seq, angles_deg)


@dataclass(frozen=True)
class Camera:
    """A calibrated pinhole: P_cam = R W + t, then (fx X / Z, fy Y / Z) px."""

    R: np.ndarray  # world -> camera rotation
    t: np.ndarray  # world -> camera translation, mm
    fx: float  # px
    fy: float  # px
    width: int  # px
    height: int  # px

    @classmethod
    def from_params(cls, p: CameraParams) -> Camera:
        """Build the camera a preset describes, honouring its Euler sequence and pose form."""
        R, t = p.pose()
        return cls(R=R, t=t, fx=float(p.fx), fy=float(p.fy), width=int(p.image_size_px[0]),
                   height=int(p.image_size_px[1]))

    @property
    def centre_mm(self) -> np.ndarray:
        """The camera centre in the world, mm."""
        return -self.R.T @ self.t

    @property
    def fov_y_rad(self) -> float:
        """Vertical field of view, rad."""
        return 2.0 * float(np.arctan(0.5 * self.height / self.fy))

    def to_camera(self, W: np.ndarray) -> np.ndarray:
        """World points (..., 3) mm into the camera frame (..., 3) mm."""
        return np.asarray(W, dtype=float) @ self.R.T + self.t

    def project(self, W: np.ndarray) -> np.ndarray:
        """World points (..., 3) mm to image points (..., 2) px."""
        c = self.to_camera(W)
        return np.stack([self.fx * c[..., 0] / c[..., 2], self.fy * c[..., 1] / c[..., 2]], axis=-1)

    def jacobian(self, W: np.ndarray) -> np.ndarray:
        """Image Jacobian dP/dW (2, 3) px/mm at one world point, in closed form."""
        X, Y, Z = self.to_camera(W)
        R = self.R
        return np.array([self.fx * (R[0] - X / Z * R[2]) / Z, self.fy * (R[1] - Y / Z * R[2]) / Z])

    def back_project(self, p_px: tuple[float, float], depth_mm: float) -> np.ndarray:
        """The world point (3,) mm seen at image point p_px at depth depth_mm (camera Z)."""
        c = np.array([p_px[0] / self.fx * depth_mm, p_px[1] / self.fy * depth_mm, depth_mm])
        return self.R.T @ (c - self.t)

    def back_project_to_plane(self, p_px: np.ndarray, point_mm: np.ndarray,
                              normal: np.ndarray) -> np.ndarray:
        """World points (..., 3) where the rays of image points (..., 2) meet a plane."""
        p = np.asarray(p_px, dtype=float)
        rays_cam = np.stack([p[..., 0] / self.fx, p[..., 1] / self.fy, np.ones(p.shape[:-1])], -1)
        rays = rays_cam @ self.R  # camera -> world directions (R^T d)
        centre = self.centre_mm
        s = ((np.asarray(point_mm) - centre) @ normal) / (rays @ normal)
        return centre + s[..., None] * rays
