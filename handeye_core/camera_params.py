"""The camera's parameter model ([camera]): a pinhole fixed in the world, and its pose.

Below params.py (which re-exports it) so that a law's model can hold a camera (the calibrated
IBVS's ``controller.ibvs.calibration``, laws/ibvs.py) without importing the whole schema.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import field_validator, model_validator

from .rotations import from_euler
from .section import Section, param

EULER_SEQUENCES = ("ZYX", "XYZ", "ZYZ", "ZXZ", "XYX", "YZY", "zyx", "xyz", "zyz", "zxz")

#: Bounds on an image, counted before any is allocated (image mode renders one per frame, the rig
#: decodes one per frame, the dashboard draws the image plane at a fixed width).
IMAGE_MPX_MAX = 400.0  # the largest camera.max_image_mpx: 400 Mpx (a 400 MB grey frame)
IMAGE_ASPECT_MAX = 16  # width / height and height / width, at most


class CameraParams(Section):
    """Pinhole camera fixed in the world; image origin at the image centre, x right, y down."""

    focal_mm: float = param(6.0, "focal length", "mm", gt=0, ui=(1.0, 50.0, 0.1))
    pixel_pitch_mm: tuple[float, float] = param(
        (4.9 / 582, 3.7 / 512), "size of one pixel along image x and y", "mm/px")
    fx_px: float | None = param(None, "focal length in pixels along x; overrides focal_mm / pitch",
                                "px", gt=0)
    fy_px: float | None = param(None, "focal length in pixels along y; overrides focal_mm / pitch",
                                "px", gt=0)
    image_size_px: tuple[int, int] = param(
        (582, 512), "image width and height; their product at most max_image_mpx, their ratio "
        f"at most {IMAGE_ASPECT_MAX}", "px")
    max_image_mpx: float = param(
        16.0, "the largest image (width x height) image mode renders and a rig camera may "
        "deliver, checked before any image is allocated; raise it for a larger sensor", "Mpx",
        gt=0, le=IMAGE_MPX_MAX)
    euler_seq: Literal[EULER_SEQUENCES] = param(  # type: ignore[valid-type]
        "ZYX", "Euler sequence of euler_deg, scipy convention (upper case intrinsic, lower extrinsic)")
    euler_deg: tuple[float, float, float] = param(
        (80.0, -70.0, -160.0), "camera rotation angles (psi, theta, phi) in euler_seq order", "deg")
    translation_mm: tuple[float, float, float] = param(
        (40.0, 10.0, 1500.0), "camera translation; its meaning follows pose_form", "mm")
    pose_form: Literal["world_to_camera", "camera_in_world"] = param(
        "world_to_camera",
        "world_to_camera: P_cam = R W + T; camera_in_world: R, T are the camera's orientation "
        "and position in the world (P_cam = R^T (W - T))")
    frame_period_s: float = param(0.0, "camera frame period; 0 = a new image every sim.dt_s", "s",
                                  ge=0, le=1.0, ui=(0.0, 0.2, 0.001))
    delay_frames: int = param(0, "measurement delay", "frames", ge=0, le=100, ui=(0, 20, 1))
    measure: Literal["projection", "image", "mujoco"] = param(
        "projection", "projection: pm is the exact projection (+ noise), in the compiled kernel; "
        "image: each frame is rendered with the [marker] and pm is what a blob detector finds in "
        "it (+ noise), also in the compiled kernel (raster.py: OpenCV's render and detector); "
        "mujoco: each frame is MuJoCo's rendering of the arm, the marker and the floor, measured "
        "by the same detector (needs the mujoco extra and an OpenGL: MUJOCO_GL=egl or osmesa)")
    max_lost_frames: int = param(10, "image mode: consecutive frames without a detection the run "
                                 "tolerates (the law keeps the last measurement); one more stops "
                                 "it as lost", "frames", ge=0, le=100000, ui=(0, 200, 1))

    @field_validator("pixel_pitch_mm", "image_size_px")
    @classmethod
    def _positive_pair(cls, value: tuple[float, float]) -> tuple[float, float]:
        if any(v <= 0 for v in value):
            raise ValueError(f"both entries must be > 0 (got {list(value)})")
        return value

    @field_validator("image_size_px")
    @classmethod
    def _aspect(cls, value: tuple[int, int]) -> tuple[int, int]:
        w, h = value
        if max(w, h) > IMAGE_ASPECT_MAX * min(w, h):
            raise ValueError(f"width / height must be between 1/{IMAGE_ASPECT_MAX} and "
                             f"{IMAGE_ASPECT_MAX} (got {list(value)})")
        return value

    @model_validator(mode="after")
    def _image_fits(self) -> CameraParams:
        w, h = self.image_size_px
        if w * h > self.max_image_mpx * 1e6:
            raise ValueError(f"image_size_px {[w, h]} is {w * h / 1e6:,.1f} Mpx, more than "
                             f"camera.max_image_mpx = {self.max_image_mpx:g} allows (raise it, "
                             f"up to {IMAGE_MPX_MAX:g}, for a larger sensor)")
        return self

    @property
    def fx(self) -> float:
        """Focal length along image x in pixels."""
        return self.fx_px if self.fx_px is not None else self.focal_mm / self.pixel_pitch_mm[0]

    @property
    def fy(self) -> float:
        """Focal length along image y in pixels."""
        return self.fy_px if self.fy_px is not None else self.focal_mm / self.pixel_pitch_mm[1]

    def pose(self) -> tuple[np.ndarray, np.ndarray]:
        """(R, t): the world -> camera rotation and translation (mm) of P_cam = R W + t, from the
        Euler angles and the pose form."""
        rot = from_euler(self.euler_seq, self.euler_deg)
        trans = np.asarray(self.translation_mm, dtype=float)
        if self.pose_form == "world_to_camera":
            return rot, trans
        return rot.T, -rot.T @ trans  # rot, trans are the camera's orientation and centre
