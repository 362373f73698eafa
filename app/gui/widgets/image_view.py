"""The image-plane view: what the camera sees, drawn into a small uint8 RGB array with numpy.

Image coordinates follow handeye_core.camera: pixels, origin at the image centre, x right, y down.
The view is scaled to ``out_width`` pixels wide (aspect kept), lines ``line_px`` thick. It shows the image border and
centre, the target (ring) and the hand (disc), both trails, and the error vector hand -> target.
Everything is vectorised (a few hundred microseconds per frame) so it can be redrawn at 30 Hz.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

BACKGROUND = (24, 26, 32)
BORDER = (200, 200, 200)
CENTRE = (110, 110, 120)
TARGET = (255, 150, 30)
TARGET_TRAIL = (205, 125, 45)
HAND = (40, 200, 255)
HAND_TRAIL = (60, 160, 215)
ERROR = (255, 60, 90)
COMPARED_HAND = (190, 160, 255)  # the compared run: faded violet, ring + dashed trail
COMPARED_TRAIL = (105, 90, 150)
REF_HAND = (235, 235, 235)  # the pinned reference: a white cross + dotted trail
REF_TRAIL = (150, 150, 150)
DETECTION = (90, 255, 90)  # image mode: the detector's centroid (a green cross)
LOST = (255, 40, 40)  # image mode: where the hand was on frames the detector lost (red dots)
_DASH = 6  # trail segments per dash (and per gap) of the compared run's trail
_DOT = 2  # trail segments per dot (and per gap) of the pinned reference's trail


@lru_cache(maxsize=16)
def _disc_offsets(radius: int, ring: bool) -> tuple[np.ndarray, np.ndarray]:
    """Row and column offsets of a filled disc (or a 2-px ring) of ``radius`` pixels."""
    r = np.arange(-radius, radius + 1)
    dy, dx = np.meshgrid(r, r, indexing="ij")
    d2 = dx * dx + dy * dy
    mask = d2 <= radius * radius
    if ring:
        mask &= d2 >= (radius - 2) ** 2
    return dy[mask], dx[mask]


class ImageView:
    """Draws the image plane of a camera of ``image_size_px`` (width, height) at ``out_width``."""

    def __init__(self, image_size_px: tuple[int, int], out_width: int = 400, line_px: int = 2):
        w, h = image_size_px
        self.line_px = max(1, int(line_px))  # trail and error-vector thickness (readable on the frustum)
        self.image_size_px = (int(w), int(h))
        self.scale = out_width / float(w)  # output pixels per image pixel
        self.width = int(out_width)
        self.height = max(1, int(round(h * self.scale)))
        self._base = self._background()
        d = np.arange(self.line_px)
        self._pen = (np.repeat(d, self.line_px)[None, :], np.tile(d, self.line_px)[None, :])

    def _background(self) -> np.ndarray:
        img = np.empty((self.height, self.width, 3), np.uint8)
        img[:] = BACKGROUND
        img[:2, :] = img[-2:, :] = img[:, :2] = img[:, -2:] = BORDER
        cy, cx = self.height // 2, self.width // 2
        arm = max(4, self.width // 40)
        img[cy, cx - arm: cx + arm + 1] = CENTRE
        img[cy - arm: cy + arm + 1, cx] = CENTRE
        return img

    def to_pixels(self, p_px: np.ndarray) -> np.ndarray:
        """Image points (..., 2) px (centre origin) to output (col, row) floats."""
        p = np.asarray(p_px, dtype=float)
        w, h = self.image_size_px
        return np.stack([(p[..., 0] + 0.5 * w) * self.scale, (p[..., 1] + 0.5 * h) * self.scale], -1)

    def _put(self, img: np.ndarray, cols: np.ndarray, rows: np.ndarray, color: tuple[int, int, int]) -> None:
        ok = (cols >= 0) & (cols < self.width) & (rows >= 0) & (rows < self.height)
        img[rows[ok], cols[ok]] = color

    def _polyline(self, img: np.ndarray, pts_px: np.ndarray, color: tuple[int, int, int],
                  dash: int = 0) -> None:
        """Draw the polyline; with ``dash`` > 0, only every other run of ``dash`` segments."""
        pts = self.to_pixels(pts_px).reshape(-1, 2)
        pts = pts[np.isfinite(pts).all(axis=1)]
        if len(pts) == 0:
            return
        if len(pts) == 1:
            self._put(img, np.round(pts[:, 0]).astype(int), np.round(pts[:, 1]).astype(int), color)
            return
        a, b = pts[:-1], pts[1:]
        if dash > 0:  # one vectorised call for all dashes (a call per dash cost ~90 ms a frame)
            on = (np.arange(len(a)) // dash) % 2 == 0
            a, b = a[on], b[on]
        # One sample per output pixel along each segment, capped so a wild point cannot explode.
        n = np.clip(np.ceil(np.abs(b - a).max(axis=1)).astype(int), 1, 2 * (self.width + self.height))
        seg = np.repeat(np.arange(len(a)), n)
        start = np.cumsum(n) - n
        frac = (np.arange(n.sum()) - np.repeat(start, n)) / np.repeat(n, n)
        p = a[seg] + (b[seg] - a[seg]) * frac[:, None]
        cols, rows = np.round(p[:, 0]).astype(int), np.round(p[:, 1]).astype(int)
        # A square pen of line_px pixels, in one indexed write (a write per pen pixel made each
        # trail cost ~1 ms, and a view with a pinned and a compared run draws four of them).
        pen = self._pen
        self._put(img, (cols[:, None] + pen[0]).ravel(), (rows[:, None] + pen[1]).ravel(), color)

    def _marker(self, img: np.ndarray, p_px: tuple[float, float], radius: int, ring: bool,
                color: tuple[int, int, int]) -> None:
        c = self.to_pixels(np.asarray(p_px))
        if not np.isfinite(c).all():
            return
        dy, dx = _disc_offsets(radius, ring)
        self._put(img, int(round(c[0])) + dx, int(round(c[1])) + dy, color)

    def render(self, target_px: tuple[float, float] | None, hand_px: tuple[float, float] | None,
               target_trail_px: np.ndarray | None = None,
               hand_trail_px: np.ndarray | None = None,
               compared_hand_px: tuple[float, float] | None = None,
               compared_trail_px: np.ndarray | None = None,
               ref_hand_px: tuple[float, float] | None = None,
               ref_trail_px: np.ndarray | None = None,
               frame: np.ndarray | None = None,
               detection_px: tuple[float, float] | None = None,
               lost_px: np.ndarray | None = None) -> np.ndarray:
        """A new (height, width, 3) uint8 image of the current image plane.

        ``compared_*`` is the compared run's hand (a ring) and its trail (dashed), drawn faded
        under the live run; ``ref_*`` the pinned reference's hand (a cross) and trail (dotted).
        Image mode: ``frame`` (the rendered 8-bit camera frame) is the background,
        ``detection_px`` the detector's centroid (a green cross; the hand disc is the true
        projection) and ``lost_px`` the hand's positions on lost frames (red dots).
        """
        img = self._base.copy() if frame is None else self._from_frame(frame)
        if target_trail_px is not None and len(target_trail_px):
            self._polyline(img, target_trail_px, TARGET_TRAIL)
        if compared_trail_px is not None and len(compared_trail_px):
            self._polyline(img, np.asarray(compared_trail_px, dtype=float), COMPARED_TRAIL, _DASH)
        if ref_trail_px is not None and len(ref_trail_px):
            self._polyline(img, np.asarray(ref_trail_px, dtype=float), REF_TRAIL, _DOT)
        if hand_trail_px is not None and len(hand_trail_px):
            self._polyline(img, hand_trail_px, HAND_TRAIL)
        radius = max(3, self.width // 60)
        if target_px is not None and hand_px is not None:
            self._polyline(img, np.array([hand_px, target_px], dtype=float), ERROR)
        if compared_hand_px is not None:
            self._marker(img, compared_hand_px, radius + 1, True, COMPARED_HAND)
        if ref_hand_px is not None:
            c = np.asarray(ref_hand_px, dtype=float)
            arm = (radius + 2) / self.scale  # in image pixels
            self._polyline(img, np.array([c - (arm, arm), c + (arm, arm)]), REF_HAND)
            self._polyline(img, np.array([c + (-arm, arm), c + (arm, -arm)]), REF_HAND)
        if lost_px is not None:
            for p in np.asarray(lost_px, dtype=float)[-200:]:
                self._marker(img, tuple(p), max(2, radius // 2), False, LOST)
        if target_px is not None:
            self._marker(img, target_px, radius + 2, True, TARGET)
        if hand_px is not None:
            self._marker(img, hand_px, radius, frame is not None, HAND)
        if detection_px is not None:
            c = np.asarray(detection_px, dtype=float)
            arm = (radius + 3) / self.scale
            self._polyline(img, np.array([c - (arm, 0.0), c + (arm, 0.0)]), DETECTION)
            self._polyline(img, np.array([c - (0.0, arm), c + (0.0, arm)]), DETECTION)
        return img

    def _from_frame(self, frame: np.ndarray) -> np.ndarray:
        """The camera frame scaled to this view, as RGB, with the view's border."""
        import cv2

        small = cv2.resize(frame, (self.width, self.height), interpolation=cv2.INTER_AREA)
        img = np.repeat(small[:, :, None], 3, axis=2)
        img[:2, :] = img[-2:, :] = img[:, :2] = img[:, -2:] = BORDER
        return img
