"""imaging.py: the rendered disc's detected centroid against the projection (itself checked
against OpenCV's cv2.projectPoints), lost detections, and seeded sensor noise."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from handeye_core.camera import Camera
from handeye_core.imaging import Renderer, detect, measure, principal_point, rim_points
from handeye_core.params import MarkerParams, Preset

# Stated bounds without noise: the detected centroid against the true projection of the hand point
# (this includes perspective: the image of a tilted disc is an ellipse whose centroid is not the
# image of the disc's centre, 0.17 px for a 41 px disc at 16 deg off axis), and against the exact
# area centroid of the projected rim (shoelace formula: the render and detect chain alone).
BOUND_PX = 0.25
CHAIN_BOUND_PX = 0.05


def _camera() -> Camera:
    return Camera.from_params(Preset().camera)


def _points(cam: Camera) -> list[tuple[float, float, np.ndarray]]:
    """Hand positions at several distances (mm) and off-axis viewing angles (deg)."""
    out = []
    for depth in (700.0, 1500.0, 3000.0):
        for angle in (0.0, 8.0, 16.0):
            for direction in (0.0, 2.3):  # two azimuths round the optical axis
                x = depth * math.tan(math.radians(angle)) * math.cos(direction)
                y = depth * math.tan(math.radians(angle)) * math.sin(direction)
                w = cam.back_project((cam.fx * x / depth, cam.fy * y / depth), depth)
                out.append((depth, angle, w))
    return out


def _area_centroid(poly: np.ndarray) -> np.ndarray:
    x, y = poly[:, 0], poly[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    cross = x * yn - xn * y
    a = cross.sum() / 2.0
    return np.array([((x + xn) * cross).sum(), ((y + yn) * cross).sum()]) / (6.0 * a)


def test_projection_agrees_with_cv2_projectPoints():
    cam = _camera()
    cx, cy = principal_point(cam.width, cam.height)
    k = np.array([[cam.fx, 0.0, cx], [0.0, cam.fy, cy], [0.0, 0.0, 1.0]])
    rvec, _ = cv2.Rodrigues(cam.R)
    for _, _, w in _points(cam):
        want, _ = cv2.projectPoints(w.reshape(1, 1, 3), rvec, cam.t, k, np.zeros(5))
        got = cam.project(w) + (cx, cy)
        assert got == pytest.approx(want.ravel(), abs=1e-9)


@pytest.mark.parametrize("blur", [0.0, 1.0])
def test_detected_centroid_is_within_a_sub_pixel_bound_of_the_projection(blur):
    cam = _camera()
    r = Renderer(cam, MarkerParams(size_mm=40.0, blur_px=blur))
    for depth, angle, w in _points(cam):
        det, img = measure(r, w)
        assert det.found, (depth, angle, det.why)
        got = np.array([det.x_px, det.y_px])
        err = np.hypot(*(got - cam.project(w)))
        assert err < BOUND_PX, f"depth {depth} mm, angle {angle} deg: {err:.3f} px"
        rim = rim_points(cam, w, 40.0) - principal_point(cam.width, cam.height)
        chain = np.hypot(*(got - _area_centroid(rim)))
        assert chain < CHAIN_BOUND_PX, f"depth {depth} mm, angle {angle} deg: {chain:.3f} px"
        assert img.dtype == np.uint8 and img.shape == (cam.height, cam.width)


def test_sensor_noise_is_seeded_and_the_detection_stays_near():
    cam = _camera()
    w = cam.back_project((40.0, -25.0), 1500.0)
    marker = MarkerParams(sensor_noise_dn=8.0, blur_px=0.7)
    a, b, c = (Renderer(cam, marker, seed) for seed in (3, 3, 4))
    ia, ib, ic = a.render(w)[0], b.render(w)[0], c.render(w)[0]
    assert (ia == ib).all() and (ia != ic).any()
    assert ia.std() > 5.0  # the noise is there, on every pixel
    det = detect(ia, marker)
    assert det.found
    assert np.hypot(det.x_px - 40.0, det.y_px + 25.0) < 0.5


def test_lost_detections_say_why():
    cam = _camera()
    marker = MarkerParams(size_mm=40.0)
    r = Renderer(cam, marker)
    behind = cam.centre_mm - 200.0 * cam.R[2]  # 200 mm behind the camera centre
    assert measure(r, behind)[0].why == "behind the camera"
    outside = cam.back_project((cam.width, 0.0), 1500.0)  # right of the image
    det = measure(r, outside)[0]
    assert not det.found and det.why in ("not found", "outside the image")
    edge = cam.back_project((cam.width / 2 - 3.0, 0.0), 1500.0)  # cut by the right border
    assert measure(r, edge)[0].why == "outside the image"
    tiny = Renderer(cam, MarkerParams(size_mm=2.0, min_area_px=10.0))
    det = measure(tiny, cam.back_project((0.0, 0.0), 3000.0))[0]  # about 0.5 px across
    assert not det.found and det.why in ("too small", "not found")


def test_a_dark_marker_on_a_bright_background_is_found():
    cam = _camera()
    marker = MarkerParams(level=20, background=200)
    w = cam.back_project((-60.0, 30.0), 1200.0)
    det = measure(Renderer(cam, marker), w)[0]
    assert det.found and np.hypot(det.x_px + 60.0, det.y_px - 30.0) < BOUND_PX
