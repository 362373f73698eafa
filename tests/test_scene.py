"""The 3D scene's geometry (app/gui/widgets/scene.py), without a browser."""

from __future__ import annotations

import numpy as np

from handeye_core.camera import Camera
from handeye_core.plant import motion_plane_normal
from handeye_core.sim import Simulation
from handeye_core.trace import INDEX

from app.gui.widgets.scene import target_on_hand_plane

_W = [INDEX["w_x"], INDEX["w_y"], INDEX["w_z"]]
_P = [INDEX["p_x"], INDEX["p_y"]]
_REF = [INDEX["p_ref_x"], INDEX["p_ref_y"]]


def test_the_hand_moves_in_the_plane_of_the_undriven_axis(paper) -> None:
    rows = Simulation(paper).run(3.0).trace.data
    n = motion_plane_normal(paper.robot)
    assert sorted(np.flatnonzero(n)) == [{"x": 0, "y": 1, "z": 2}[a] for a in "xyz"
                                         if a not in paper.robot.axis_map]
    along = rows[:, _W] @ n
    assert np.ptp(along) == 0.0  # the plane the target is drawn on is the hand's


def test_the_3d_target_is_on_the_hands_plane_and_on_the_hand_when_the_image_error_is_small(
        paper) -> None:
    rows = Simulation(paper).run(paper.scenario.duration_s).trace.data
    cam = Camera.from_params(paper.camera)
    n = motion_plane_normal(paper.robot)
    hand = rows[:, _W]
    target = target_on_hand_plane(cam, rows[:, _REF], hand[0], n)
    np.testing.assert_allclose(target @ n, hand[0] @ n, atol=1e-9)  # on the plane
    # It projects back onto the target pixel: it is the target, where the hand must be.
    np.testing.assert_allclose(cam.project(target), rows[:, _REF], atol=1e-6)
    err = np.linalg.norm(rows[:, _P] - rows[:, _REF], axis=1)
    small = err < 1.5
    assert small.sum() > 100
    gap = np.linalg.norm(target[small] - hand[small], axis=1)
    # A pixel at the hand's depth is depth / f mm; the gap is that times the image error.
    depth = (hand[small] - cam.centre_mm) @ cam.R[2]
    bound = err[small] * depth / min(cam.fx, cam.fy) / abs(cam.R[2] @ n) + 1e-6
    assert gap.max() < 5.0
    assert (gap <= 1.5 * bound).all()
