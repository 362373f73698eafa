"""Image mode's camera: render the hand's marker into an 8-bit frame, and find it again.

:class:`Renderer` draws what the preset's camera sees: a uniform background and the hand's marker
(params.MarkerParams: a flat disc of ``size_mm`` centred on the hand point W, facing the camera),
as the perspective projection of its rim, filled anti-aliased at 1/256 px (``cv2.fillPoly`` with
``LINE_AA`` and ``shift=8``), then an optional defocus blur (Gaussian) and sensor noise (Gaussian,
seeded), at the camera's resolution.

:func:`detect` is the blob detector the loop measures with: threshold half-way between the
marker's and the background's grey level, the largest connected component, then the centroid of
the grey levels above background in a window around it (``cv2.moments``), which is sub-pixel
because the rim is anti-aliased. A blob was chosen over ``cv2.aruco``: the paper's marker is a
point feature whose centre is the measurement, the shipped presets see it at 10-30 px across
(a tag needs its cells resolved, at least about 30 px for a 4x4 tag, and gives corners, not a
centre), and moments of a grey blob are what ViSP's vpDot2 tracker measures.

Image coordinates: OpenCV's, pixel centres at integers; the camera model's origin (camera.py, at
the image centre) is pixel ((width - 1) / 2, (height - 1) / 2). Needs ``opencv-python-headless`` (a
dependency of handeye; imported on first use, so the rest of the core loads without it).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from .camera import IN_FRONT_MM, Camera
from .params import MarkerParams

SHIFT = 8  # fractional bits of the polygon's vertices (1/256 px)
SUPER = 8  # sub-pixels per pixel (per axis) of the coverage a disc is drawn with
MAX_SUPER_PX = 2_000_000  # a larger disc is drawn with fewer sub-pixels
RIM_MIN, RIM_MAX = 32, 256  # vertices of the projected rim (more for a larger disc)
FAR_PX = 1.0e5  # a rim further out than this is not drawn (int32 fixed point at 8x, 1/256 px)


def _cv2():
    try:
        import cv2
    except ImportError as exc:  # the camera extra is not installed
        raise RuntimeError("camera.measure = \"image\" needs OpenCV: pip install "
                           "opencv-python-headless") from exc
    return cv2


@dataclass(frozen=True)
class Detection:
    """What the detector found in one frame: the centroid in the camera model's image
    coordinates (px, origin at the image centre), or why nothing was found."""

    found: bool
    x_px: float = math.nan
    y_px: float = math.nan
    area_px: float = 0.0
    why: str = ""  # "", "behind the camera", "outside the image", "too small", "not found"


def principal_point(width: int, height: int) -> tuple[float, float]:
    """The image centre in OpenCV pixel coordinates (pixel centres at integers)."""
    return (width - 1) / 2.0, (height - 1) / 2.0


@functools.cache
def _unit_circle(k: int) -> tuple[np.ndarray, np.ndarray]:
    th = np.linspace(0.0, 2.0 * math.pi, k, endpoint=False)
    return np.cos(th)[:, None], np.sin(th)[:, None]


def rim_points(cam: Camera, w_mm: np.ndarray, diameter_mm: float) -> np.ndarray | None:
    """The marker's rim projected into OpenCV pixel coordinates (n, 2), None when any of it is
    not in front of the camera. The disc is centred on W and faces the camera centre."""
    c = cam.to_camera(w_mm)
    x, y, z = float(c[0]), float(c[1]), float(c[2])
    dist = math.sqrt(x * x + y * y + z * z)
    if not z > IN_FRONT_MM:
        return None
    nx, ny, nz = x / dist, y / dist, z / dist  # the disc's normal, along the line of sight
    # a = n x e_y (or n x e_x near the vertical), b = n x a: the disc's two in-plane axes
    a = (-nz, 0.0, nx) if abs(ny) < 0.9 else (0.0, nz, -ny)
    na = math.sqrt(a[0] ** 2 + a[1] ** 2 + a[2] ** 2)
    a = (a[0] / na, a[1] / na, a[2] / na)
    b = (ny * a[2] - nz * a[1], nz * a[0] - nx * a[2], nx * a[1] - ny * a[0])
    r = 0.5 * diameter_mm
    k = int(min(max(RIM_MIN, 4 * math.ceil(cam.fx * diameter_mm / z)), RIM_MAX))
    cos, sin = _unit_circle(k)
    rim = c + r * (cos * np.asarray(a) + sin * np.asarray(b))
    if not (rim[:, 2] > IN_FRONT_MM).all():
        return None
    cx, cy = principal_point(cam.width, cam.height)
    return np.stack([cam.fx * rim[:, 0] / rim[:, 2] + cx, cam.fy * rim[:, 1] / rim[:, 2] + cy], 1)


class Renderer:
    """Frames of one camera looking at one marker; sensor noise seeded (same seed, same frames)."""

    def __init__(self, cam: Camera, marker: MarkerParams, seed: int = 0):
        self.cv2 = _cv2()
        self.cam = cam
        self.marker = marker
        self._rng = np.random.default_rng([seed, 19])  # a stream apart from noise.py's
        self._noise = np.empty((cam.height, cam.width), dtype=np.int16)

    def set_marker(self, marker: MarkerParams) -> None:
        """Draw with new marker settings from the next frame on."""
        self.marker = marker

    def _fill(self, img: np.ndarray, rim: np.ndarray) -> None:
        """Draw the disc of this rim with its exact area coverage at every pixel: filled at
        SUPER x SUPER sub-pixels in a window round it, then averaged (cv2.INTER_AREA)."""
        cv2, m = self.cv2, self.marker
        h, w = img.shape
        lo = np.maximum(np.floor(rim.min(0)).astype(int) - 1, 0)
        hi = np.minimum(np.ceil(rim.max(0)).astype(int) + 2, (w, h))
        if not (hi > lo).all():
            return  # wholly outside the image
        size = hi - lo
        k = int(max(1, min(SUPER, math.isqrt(int(MAX_SUPER_PX // max(size[0] * size[1], 1))))))
        mask = np.zeros((size[1] * k, size[0] * k), dtype=np.uint8)
        # pixel i of the window covers [i - 0.5, i + 0.5]: its sub-pixel j has centre
        # (j + 0.5) / k - 0.5, so an image coordinate u is sub-pixel coordinate (u + 0.5) k - 0.5
        sub = (rim - lo + 0.5) * k - 0.5
        pts = np.round(sub * (1 << SHIFT)).astype(np.int32)
        cv2.fillPoly(mask, [pts], 255, cv2.LINE_8, SHIFT)
        cover = cv2.resize(mask, (int(size[0]), int(size[1])), interpolation=cv2.INTER_AREA
                           ).astype(np.float32) / 255.0 if k > 1 else mask / 255.0
        win = img[lo[1]:hi[1], lo[0]:hi[0]]
        win[...] = np.rint(m.background + (m.level - m.background) * cover).astype(np.uint8)

    def render(self, w_mm: np.ndarray) -> tuple[np.ndarray, bool]:
        """The 8-bit frame (height, width) seeing the hand at W mm, and whether the marker was
        in front of the camera (else the frame is background only)."""
        cv2, m, cam = self.cv2, self.marker, self.cam
        img = np.full((cam.height, cam.width), m.background, dtype=np.uint8)
        rim = rim_points(cam, np.asarray(w_mm, dtype=float), m.size_mm)
        if rim is not None and np.abs(rim).max() < FAR_PX:
            self._fill(img, rim)
            if m.blur_px > 0.0:  # blur a window round the disc: the rest is uniform
                pad = int(math.ceil(4.0 * m.blur_px)) + 2
                lo = np.maximum(np.floor(rim.min(0)).astype(int) - pad, 0)
                hi = np.minimum(np.ceil(rim.max(0)).astype(int) + pad + 1,
                                (cam.width, cam.height))
                if (hi > lo).all():
                    win = img[lo[1]:hi[1], lo[0]:hi[0]]
                    win[...] = cv2.GaussianBlur(win, (0, 0), m.blur_px,
                                                borderType=cv2.BORDER_REPLICATE)
        if m.sensor_noise_dn > 0.0:
            # OpenCV's generator is 4x faster than numpy's on a full frame; it is seeded per frame
            # from this renderer's own stream (OpenCV's is per thread), so frames are repeatable
            cv2.setRNGSeed(int(self._rng.integers(1, 2**31 - 1)))
            cv2.randn(self._noise, 0.0, m.sensor_noise_dn)
            img = cv2.add(img, self._noise, dtype=cv2.CV_8U)  # saturating at 0 and 255
        return img, rim is not None


def detect(img: np.ndarray, marker: MarkerParams) -> Detection:
    """The marker's sub-pixel centroid in an 8-bit frame (see the module docstring)."""
    cv2 = _cv2()
    h, w = img.shape[:2]
    bright = marker.level > marker.background
    thr = 0.5 * (marker.level + marker.background)
    kind = cv2.THRESH_BINARY if bright else cv2.THRESH_BINARY_INV
    _, mask = cv2.threshold(img, thr, 255, kind)
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    if not contours:
        return Detection(False, why="not found")
    boxes = [cv2.boundingRect(c) for c in contours]
    x0, y0, bw, bh = max(boxes, key=lambda b: b[2] * b[3])  # the largest blob
    area = float(cv2.countNonZero(mask[y0:y0 + bh, x0:x0 + bw]))
    if x0 == 0 or y0 == 0 or x0 + bw == w or y0 + bh == h:  # cut by the image border
        return Detection(False, area_px=area, why="outside the image")
    if area < marker.min_area_px:
        return Detection(False, area_px=area, why="too small")
    pad = 2 + int(math.ceil(3.0 * marker.blur_px))
    xa, ya = max(x0 - pad, 0), max(y0 - pad, 0)
    xb, yb = min(x0 + bw + pad, w), min(y0 + bh + pad, h)
    win = img[ya:yb, xa:xb].astype(np.float32) - np.float32(marker.background)
    mo = cv2.moments(win if bright else -win)
    if not mo["m00"] > 0.0:
        return Detection(False, area_px=area, why="not found")
    cx, cy = principal_point(w, h)
    return Detection(True, xa + mo["m10"] / mo["m00"] - cx, ya + mo["m01"] / mo["m00"] - cy,
                     float(area))


def measure(renderer: Renderer, w_mm: np.ndarray) -> tuple[Detection, np.ndarray]:
    """Render the frame of hand position W and detect the marker in it."""
    img, in_front = renderer.render(w_mm)
    if not in_front:
        return Detection(False, why="behind the camera"), img
    return detect(img, renderer.marker), img
