"""The pinhole camera against OpenCV's projectPoints and finite differences."""

from __future__ import annotations

import numpy as np
import pytest

from handeye_core.camera import Camera, rotation_from_euler
from handeye_core.params import CameraParams

cv2 = pytest.importorskip("cv2", reason="opencv-python-headless is a test extra")


def _opencv_project(cam: Camera, W: np.ndarray) -> np.ndarray:
    rvec, _ = cv2.Rodrigues(cam.R)
    K = np.array([[cam.fx, 0.0, 0.0], [0.0, cam.fy, 0.0], [0.0, 0.0, 1.0]])  # origin at centre
    pts, _ = cv2.projectPoints(W.reshape(-1, 1, 3), rvec, cam.t.reshape(3, 1), K, np.zeros(5))
    return pts.reshape(-1, 2)


def _points_in_front(cam: Camera, rng: np.random.Generator, n: int = 50) -> np.ndarray:
    c = np.column_stack([rng.uniform(-300, 300, n), rng.uniform(-300, 300, n), rng.uniform(800, 2500, n)])
    return (c - cam.t) @ cam.R  # camera -> world: R^T (c - t)


@pytest.mark.parametrize("params", [
    CameraParams(),
    CameraParams(euler_seq="XYZ", euler_deg=(10.0, 20.0, -30.0), translation_mm=(5.0, -40.0, 900.0)),
    CameraParams(pose_form="camera_in_world", euler_deg=(90.0, 0.0, 180.0),
                 translation_mm=(300.0, 0.0, 1500.0), fx_px=800.0, fy_px=750.0),
])
def test_projection_matches_opencv(params):
    cam = Camera.from_params(params)
    W = _points_in_front(cam, np.random.default_rng(0))
    np.testing.assert_allclose(cam.project(W), _opencv_project(cam, W), rtol=1e-9, atol=1e-7)


def test_paper_intrinsics():
    cam = Camera.from_params(CameraParams())
    assert cam.fx == pytest.approx(6 / (4.9 / 582))
    assert cam.fy == pytest.approx(6 / (3.7 / 512))


def test_euler_sequence_is_scipy_intrinsic_zyx():
    # ZYX intrinsic = Rz(psi) Ry(theta) Rx(phi), written out by hand.
    psi, theta, phi = np.radians([80.0, -70.0, -160.0])
    Rz = np.array([[np.cos(psi), -np.sin(psi), 0], [np.sin(psi), np.cos(psi), 0], [0, 0, 1]])
    Ry = np.array([[np.cos(theta), 0, np.sin(theta)], [0, 1, 0], [-np.sin(theta), 0, np.cos(theta)]])
    Rx = np.array([[1, 0, 0], [0, np.cos(phi), -np.sin(phi)], [0, np.sin(phi), np.cos(phi)]])
    np.testing.assert_allclose(rotation_from_euler("ZYX", (80.0, -70.0, -160.0)), Rz @ Ry @ Rx,
                               atol=1e-12)


def test_pose_forms_are_inverse_of_each_other():
    a = Camera.from_params(CameraParams())
    centre = a.centre_mm
    R_wc = a.R.T  # camera orientation in the world
    angles = tuple(np.degrees(__import__("scipy").spatial.transform.Rotation.from_matrix(R_wc)
                              .as_euler("ZYX")))
    b = Camera.from_params(CameraParams(pose_form="camera_in_world", euler_deg=angles,
                                        translation_mm=tuple(centre)))
    W = _points_in_front(a, np.random.default_rng(1))
    np.testing.assert_allclose(a.project(W), b.project(W), atol=1e-8)


@pytest.mark.parametrize("seed", range(5))
def test_jacobian_matches_central_differences(seed):
    cam = Camera.from_params(CameraParams())
    W = _points_in_front(cam, np.random.default_rng(seed), 1)[0]
    eps = 1e-3
    fd = np.column_stack([(cam.project(W + eps * e) - cam.project(W - eps * e)) / (2 * eps)
                          for e in np.eye(3)])
    np.testing.assert_allclose(cam.jacobian(W), fd, rtol=1e-6, atol=1e-9)


def test_back_projection_round_trip():
    cam = Camera.from_params(CameraParams())
    for p in [(0.0, 0.0), (150.0, -20.0), (-250.0, 200.0)]:
        W = cam.back_project(p, 1234.0)
        np.testing.assert_allclose(cam.project(W), p, atol=1e-9)
        assert cam.to_camera(W)[2] == pytest.approx(1234.0)
    plane_pt, normal = cam.back_project((0.0, 0.0), 1500.0), np.array([1.0, 0.0, 0.0])
    hits = cam.back_project_to_plane(np.array([[10.0, 20.0], [-100.0, 50.0]]), plane_pt, normal)
    np.testing.assert_allclose(cam.project(hits), [[10.0, 20.0], [-100.0, 50.0]], atol=1e-8)
    np.testing.assert_allclose(hits[:, 0], plane_pt[0])


def test_paper_camera_reading_gives_the_decoupled_jacobian():
    # The shipped reading: on robot (y, z) the planar Jacobian at the image origin is close to
    # diagonal with positive entries near the paper's J_hat (paper-model.md: ~[[0.466, -0.087],
    # [0.085, 0.514]] px/mm).
    cam = Camera.from_params(CameraParams())
    J = cam.jacobian(cam.back_project((0.0, 0.0), 1500.0))[:, [1, 2]]
    np.testing.assert_allclose(J, [[0.466, -0.087], [0.085, 0.514]], atol=0.005)
    assert J[0, 0] > 0 and J[1, 1] > 0
