"""The 3D scene's geometry (app/gui/widgets/scene.py), without a browser."""

from __future__ import annotations

import numpy as np

from handeye_core.camera import Camera
from handeye_core.plant import motion_plane_normal
from handeye_core.sim import Simulation
from handeye_core.trace import INDEX

from app.gui.widgets.scene_geometry import target_on_hand_plane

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


def test_the_viewer_is_above_the_floor_for_every_camera_direction() -> None:
    from app.gui.widgets.scene_geometry import ELEVATION_DEG, view_direction

    lo, hi = np.radians(ELEVATION_DEG)
    for axis in ([0.94, -0.12, -0.32], [0.0, 0.0, -1.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0],
                 [0.3, 0.4, -0.87]):
        d = view_direction(np.asarray(axis) / np.linalg.norm(axis))
        assert abs(np.linalg.norm(d) - 1.0) < 1e-12
        assert lo - 1e-9 <= np.arcsin(d[2]) <= hi + 1e-9  # never edge-on, never under the floor
    # Over a camera looking straight down the viewer looks down steeply (not edge-on).
    assert np.degrees(np.arcsin(view_direction(np.array([0.0, 0.0, -1.0]))[2])) >= 44.0


def test_the_frustum_has_the_stated_depth_at_any_field_of_view(paper) -> None:
    """viser draws a frustum of volume scale^3 (x y z / 3 with x, y its far half-widths and z its
    depth, viser's CameraFrustum): the marks framing uses are that frustum."""
    from app.gui.widgets.scene_geometry import FRUSTUM_DEPTH_M, MM, camera_marks_mm, frustum_scale

    from handeye_core.presets import load_builtin

    for cam in (Camera.from_params(paper.camera),  # non-square pixels (fx != fy)
                Camera.from_params(load_builtin("paper-experiment").camera)):
        marks = camera_marks_mm(cam) * MM
        corners = marks[1:5] - marks[0]
        depth = corners @ cam.R[2]
        np.testing.assert_allclose(depth, FRUSTUM_DEPTH_M, rtol=1e-9)
        hx = np.abs(corners @ cam.R[0]).max()
        hy = np.abs(corners @ cam.R[1]).max()
        np.testing.assert_allclose(hx * hy * FRUSTUM_DEPTH_M / 3.0, frustum_scale(cam) ** 3,
                                   rtol=1e-9)


def test_a_warm_start_that_carried_a_joint_under_the_floor_is_left_for_a_pose_over_it(
        paper) -> None:
    """The frame-to-frame pose (follow_pose) keeps the warm-started IK only while it clears the
    floor: from a last pose reaching the hand with the elbow under the floor (paper-simulation's
    IK from home), the next pose still reaches the hand and has every joint over the floor."""
    from handeye_core.arm import Arm

    from app.gui.widgets.scene_geometry import REACH_TOL_MM, follow_pose

    cam, arm = Camera.from_params(paper.camera), Arm.from_params(paper.arm)
    hand = cam.back_project(paper.robot.start_px, paper.robot.start_depth_mm)
    home = np.radians(np.asarray(paper.arm.home_deg))
    floor = paper.arm.base_position_mm[2]
    under, _ = arm.solve(hand, home)
    frames = arm.frames_world_mm(under)
    assert np.linalg.norm(frames[6, :3, 3] - hand) <= REACH_TOL_MM
    assert frames[1:, 2, 3].min() < floor - 100.0  # the case: reached, the elbow under
    warm, _ = arm.solve(hand, under)  # the plain warm start stays there
    assert arm.frames_world_mm(warm)[1:, 2, 3].min() < floor
    frames = arm.frames_world_mm(follow_pose(arm, hand, under, home, floor))
    assert np.linalg.norm(frames[6, :3, 3] - hand) <= REACH_TOL_MM
    assert frames[1:, 2, 3].min() > floor
    # A warm start over the floor is kept as it is (a smooth motion, no jump between seeds).
    over = follow_pose(arm, hand, None, home, floor)
    nudged = hand + np.array([0.0, 5.0, 0.0])
    step = follow_pose(arm, nudged, over, home, floor)
    assert np.array_equal(step, arm.solve(nudged, over)[0])


def test_the_point_arm_reaches_the_hand_over_the_floor_or_is_marked_out_of_reach(paper) -> None:
    import viser

    from handeye_core.arm import Arm
    from handeye_core.presets import load_builtin

    from app.gui.widgets.scene_geometry import REACH_TOL_MM, ik_pose_over_floor
    from app.gui.widgets.ur5 import HOUSINGS_MM, OUT_OF_REACH, UR5View

    for preset in (paper, load_builtin("paper-experiment")):
        cam, arm = Camera.from_params(preset.camera), Arm.from_params(preset.arm)
        hand = cam.back_project(preset.robot.start_px, preset.robot.start_depth_mm)
        home = np.radians(np.asarray(preset.arm.home_deg))
        q, reached = ik_pose_over_floor(arm, hand, home, preset.arm.base_position_mm[2])
        frames = arm.frames_world_mm(q)
        assert reached and np.linalg.norm(frames[6, :3, 3] - hand) <= REACH_TOL_MM
        # No joint under the floor (from home alone the elbow of paper-simulation's is).
        assert frames[1:, 2, 3].min() > preset.arm.base_position_mm[2]
    far = arm.base_position_mm + np.array([3000.0, 0.0, 0.0])
    assert not arm.reachable(far)
    q, reached = ik_pose_over_floor(arm, far, home, 0.0)
    assert not reached
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        view = UR5View(server.scene, "/arm", arm.frames_world_mm(home))
        assert not view.gap.visible and not view.label.visible
        view.show(arm.frames_world_mm(q), reached=False, hand_mm=far)
        assert view.gap.visible and view.label.visible
        caps = np.asarray(view.node.batched_colors)[: len(HOUSINGS_MM)]
        assert (caps == OUT_OF_REACH).all()
        np.testing.assert_allclose(np.asarray(view.gap.points)[0, 1], far * 0.001, rtol=1e-6)
        assert view.node.opacity is None  # solid
    finally:
        server.stop()


def test_the_legend_names_what_is_drawn() -> None:
    from app.gui.panels.live import legend_markdown

    point = legend_markdown("point", "projection", False, True)
    assert "pale" not in point and "see-through" not in point
    assert "IK" in point and "compared run" not in point and "out of reach" not in point
    assert "lost frames" not in point and "frustum" in point and "floor" in point
    assert "joint angles, resolved rate" in legend_markdown("arm")
    assert "MuJoCo" in legend_markdown("mujoco")
    assert "compared run" in legend_markdown(compared=True)
    assert "out of reach" in legend_markdown(reached=False)
    assert "lost frames" in legend_markdown(measure="image")


def test_the_floor_is_under_every_hand_the_run_asks_for_and_the_arm_stays_over_it() -> None:
    """Where a circle task takes the hand under the arm's base (ibvs-circle's reaches 208 mm
    under it), the floor is lowered under the work space (the base on a pedestal); along the whole
    run the hand and every joint of the frame-to-frame pose stay over it."""
    from handeye_core.arm import Arm
    from handeye_core.presets import load_builtin

    from app.gui.widgets.scene_geometry import (FLOOR_UNDER_PATH_MM, REACH_TOL_MM, floor_z_mm,
                                                follow_pose, start_pose)

    for name in ("ibvs-circle", "paper-simulation"):
        p = load_builtin(name)
        cam, arm = Camera.from_params(p.camera), Arm.from_params(p.arm)
        rows = Simulation(p).run(p.scenario.duration_s).trace.data[::200]
        floor = floor_z_mm(p, cam)
        assert floor < p.arm.base_position_mm[2] - 200.0  # the case: the task goes under the base
        assert rows[:, _W[2]].min() > floor + 0.5 * FLOOR_UNDER_PATH_MM
        home = np.radians(np.asarray(p.arm.home_deg))
        q = start_pose(p, arm, rows[0, _W], floor)
        for hand in rows[:, _W]:
            q = follow_pose(arm, hand, q, home, floor)
            frames = arm.frames_world_mm(q)
            assert np.linalg.norm(frames[6, :3, 3] - hand) <= REACH_TOL_MM, name
            assert frames[1:, 2, 3].min() > floor, name
    # A task over the base keeps the floor at the base (paper-experiment: no pedestal).
    p = load_builtin("paper-experiment")
    assert floor_z_mm(p, Camera.from_params(p.camera)) == p.arm.base_position_mm[2]


def test_a_new_run_starts_the_arm_from_its_own_start_whenever_the_view_first_sees_it(paper) -> None:
    """After a Load the arm is posed as for a fresh start, whether the render thread saw the new
    run's empty first view or (busy) first saw it a second in: the pose it shows then must not
    depend on the run shown before it (by continuity from the old pose, the IK would stay on
    another branch for the whole run). Checked against a scene that only ever saw the new run."""
    from types import SimpleNamespace

    import viser

    from handeye_core.presets import load_builtin

    from app.gui.widgets.scene import SceneView
    from app.runtime.editor import PresetEditor
    from app.runtime.runner import Runner

    other = load_builtin("paper-experiment")
    old_rows = Simulation(paper).run(paper.scenario.duration_s).trace.data
    new_rows = Simulation(other).run(1.0).trace.data

    def view(preset, rows, generation):
        return SimpleNamespace(preset=preset, rows=rows, generation=generation, q=None,
                               compared=None)

    # Two servers: two scenes on one would share (and replace) each other's nodes.
    servers = [viser.ViserServer(host="127.0.0.1", port=0, verbose=False) for _ in range(2)]
    try:
        image = np.zeros((48, 64, 3), np.uint8)
        seen_old = SceneView(servers[0], PresetEditor(Runner(paper), paper, "a"), image)
        for end in np.linspace(1, len(old_rows), 40).astype(int):  # the old run, frame by frame
            seen_old.update(view(paper, old_rows[:end], 1), image)
        seen_old.update(view(other, new_rows, 2), image)  # the new run, first seen a second in
        fresh = SceneView(servers[1], PresetEditor(Runner(other), other, "b"), image)
        fresh.update(view(other, new_rows, 5), image)
        np.testing.assert_allclose(seen_old.arm.node.batched_positions,
                                   fresh.arm.node.batched_positions, atol=1e-6)
        np.testing.assert_array_equal(seen_old.grid.position, fresh.grid.position)  # its floor
        # Its first empty view, when seen (a Reset), shows the start again.
        seen_old.update(view(other, new_rows[:0], 3), image)
        fresh.update(view(other, new_rows[:0], 6), image)
        np.testing.assert_allclose(seen_old.arm.node.batched_positions,
                                   fresh.arm.node.batched_positions, atol=1e-6)
    finally:
        for server in servers:
            server.stop()
