"""The 3D scene: ground grid, UR5 from primitives, hand and target with trails, camera frustum.

World = the robot base frame of handeye_core, in millimetres; the scene is drawn in metres
(``MM`` = 0.001), the unit viser's camera and grid expect. The camera frustum sits at the camera's
true pose (OpenCV axes, like handeye_core.camera) and shows the live image-plane view as its
image. It hangs under a transform gizmo: dragging the gizmo moves the camera of the running
simulation (the paper's point: the hand keeps tracking without recalibration).
"""

from __future__ import annotations

import logging
import threading

import numpy as np
import viser
from scipy.spatial.transform import Rotation

from handeye_core.arm import Arm
from handeye_core.camera import Camera
from handeye_core.params import ArmParams, CameraParams, Preset
from handeye_core.trace import INDEX

from app.gui.widgets.notify import notify
from app.runtime.editor import PresetEditor
from app.runtime.runner import RunView

log = logging.getLogger(__name__)

MM = 0.001  # scene metres per world millimetre
HAND_COLOR = (40, 200, 255)
TARGET_COLOR = (255, 150, 30)
ARM_COLOR = (120, 130, 150)
ARM_LOST_COLOR = (200, 80, 80)  # the IK cannot reach the hand (point kinematics)
JOINT_COLOR = (60, 70, 90)
TRAIL_POINTS = 400  # points per 3D trail
GHOST_COLOR = (190, 160, 255)  # the comparison run (faded violet, dashed trail)

_W = [INDEX["w_x"], INDEX["w_y"], INDEX["w_z"]]
_REF = [INDEX["p_ref_x"], INDEX["p_ref_y"]]


def wxyz_of(R: np.ndarray) -> np.ndarray:
    """Quaternion (w, x, y, z) of a rotation matrix."""
    x, y, z, w = Rotation.from_matrix(R).as_quat()
    return np.array([w, x, y, z])


def camera_pose(camera: Camera) -> tuple[np.ndarray, np.ndarray]:
    """(camera-to-world rotation, camera centre mm) of a handeye camera."""
    return camera.R.T, camera.centre_mm


def camera_params_from_pose(params: CameraParams, wxyz: np.ndarray, position_m: np.ndarray) -> dict:
    """The ``euler_deg`` and ``translation_mm`` giving the camera the pose of a scene node.

    Honours the preset's Euler sequence and pose form, so a dragged camera saves in the same
    convention it was loaded in.
    """
    w, x, y, z = (float(c) for c in wxyz)
    R_cw = Rotation.from_quat([x, y, z, w]).as_matrix()
    centre = np.asarray(position_m, dtype=float) / MM
    if params.pose_form == "camera_in_world":
        rot, trans = R_cw, centre
    else:  # world_to_camera: P_cam = R W + t with R = R_cw^T, t = -R centre
        rot = R_cw.T
        trans = -rot @ centre
    euler = Rotation.from_matrix(rot).as_euler(params.euler_seq, degrees=True)
    return {"camera.euler_deg": [round(float(a), 3) for a in euler],
            "camera.translation_mm": [round(float(t), 2) for t in trans]}


def segments(points: np.ndarray) -> np.ndarray:
    """A polyline (N, 3) as line segments (N-1, 2, 3) float32."""
    p = np.asarray(points, dtype=np.float32)
    if len(p) < 2:
        return np.zeros((1, 2, 3), np.float32) + (p[:1] if len(p) else 0.0)
    return np.stack([p[:-1], p[1:]], axis=1)


def _decimate(a: np.ndarray, n: int) -> np.ndarray:
    if len(a) <= n:
        return a
    idx = np.linspace(0, len(a) - 1, n).round().astype(int)
    return a[idx]


class SceneView:
    """Builds the scene once and updates it from a RunView (call from one thread)."""

    def __init__(self, server: viser.ViserServer, editor: PresetEditor, frustum_image: np.ndarray):
        self.server = server
        self.editor = editor
        self._dragging = False
        self._lock = threading.Lock()
        self._arm_key: ArmParams | None = None
        self._arm: Arm | None = None
        self._q: np.ndarray | None = None
        self._arm_ok = True
        self._cam_key: CameraParams | None = None
        self._camera: Camera | None = None
        preset = editor.preset
        scene = server.scene
        scene.set_up_direction("+z")
        # No shadow pass: it doubles the cost of every frame in software WebGL (measured: a
        # browser without a GPU answers input in half the time), and the scene reads well without.
        scene.configure_default_lights(cast_shadow=False)
        base_z = preset.arm.base_position_mm[2] * MM
        self.grid = scene.add_grid("/ground", width=4.0, height=4.0, cell_size=0.1,
                                   section_size=0.5, position=(-0.5, 0.0, base_z),
                                   shadow_opacity=0.0)
        scene.add_frame("/world", axes_length=0.15, axes_radius=0.004)
        self.arm_links = scene.add_line_segments(
            "/arm/links", np.zeros((6, 2, 3), np.float32), colors=ARM_COLOR, thickness=0.06,
            thickness_units="world")
        self.arm_joints = scene.add_point_cloud(
            "/arm/joints", np.zeros((7, 3), np.float32), colors=JOINT_COLOR, point_size=0.045,
            point_shape="circle")
        self.hand = scene.add_icosphere("/hand", radius=0.025, color=HAND_COLOR)
        self.target = scene.add_icosphere("/target", radius=0.02, color=TARGET_COLOR)
        self.hand_trail = scene.add_line_segments(
            "/hand_trail", np.zeros((1, 2, 3), np.float32), colors=HAND_COLOR, thickness=2.0,
            thickness_units="screen")
        self.target_trail = scene.add_line_segments(
            "/target_trail", np.zeros((1, 2, 3), np.float32), colors=TARGET_COLOR, thickness=2.0,
            thickness_units="screen")
        self.ghost_hand = scene.add_icosphere("/ghost/hand", radius=0.022, color=GHOST_COLOR,
                                              opacity=0.45, visible=False)
        self.ghost_trail = scene.add_line_segments(
            "/ghost/trail", np.zeros((1, 2, 3), np.float32), colors=GHOST_COLOR, thickness=1.5,
            thickness_units="screen", visible=False)
        cam = self.camera_of(preset)
        R_cw, centre = camera_pose(cam)
        self.gizmo = scene.add_transform_controls(
            "/camera", scale=0.3, wxyz=wxyz_of(R_cw), position=centre * MM)
        self.frustum = scene.add_camera_frustum(
            "/camera/frustum", fov=cam.fov_y_rad, aspect=cam.width / cam.height, scale=0.2,
            thickness=0.006, image=frustum_image, color=(40, 40, 40), jpeg_quality=80)
        self.gizmo.on_update(self._on_gizmo)
        editor.add_listener(self._on_preset)

    # -- cached derived objects -------------------------------------------------------------------
    def camera_of(self, preset: Preset) -> Camera:
        if preset.camera != self._cam_key:
            self._cam_key, self._camera = preset.camera, Camera.from_params(preset.camera)
        assert self._camera is not None
        return self._camera

    def arm_of(self, preset: Preset) -> Arm:
        a = preset.arm
        if a != self._arm_key:
            self._arm_key = a
            self._arm = Arm.from_params(a)
            self._q = np.radians(np.asarray(a.home_deg))
        assert self._arm is not None
        return self._arm

    # -- camera gizmo -----------------------------------------------------------------------------
    def _on_gizmo(self, event: viser.TransformControlsEvent) -> None:
        phase = getattr(event, "phase", "update")
        self._dragging = phase in ("start", "update")
        if self.editor.is_syncing():
            return
        g = self.gizmo
        updates = camera_params_from_pose(self.editor.preset.camera, np.asarray(g.wxyz),
                                          np.asarray(g.position))
        problems = self.editor.change(updates)
        if problems:
            notify(event.client, "Refused: camera pose", "\n".join(problems), ok=False)

    def _on_preset(self, preset: Preset) -> None:
        """Move the gizmo when the camera was changed elsewhere (not while it is dragged)."""
        if self._dragging:
            return
        cam = self.camera_of(preset)
        R_cw, centre = camera_pose(cam)
        with self.server.atomic():
            self.gizmo.wxyz = wxyz_of(R_cw)
            self.gizmo.position = centre * MM
            self.frustum.fov = cam.fov_y_rad
            self.frustum.aspect = cam.width / cam.height

    # -- per-frame update -------------------------------------------------------------------------
    def update(self, view: RunView, image: np.ndarray) -> None:
        """Move everything to the state in ``view``; ``image`` is the image-plane view."""
        rows = view.rows
        preset = view.preset
        cam = self.camera_of(preset)
        self.frustum.image = image
        self._update_ghost(view)
        if len(rows) == 0:
            return
        hand = rows[-1, _W]
        self.hand.position = hand * MM
        normal = cam.R[2]  # the optical axis: the hand's plane faces the camera
        target = cam.back_project_to_plane(rows[-1, _REF], hand, normal)
        self.target.position = target * MM
        trail = _decimate(rows, TRAIL_POINTS)
        self.hand_trail.points = segments(trail[:, _W] * MM)
        self.target_trail.points = segments(
            cam.back_project_to_plane(trail[:, _REF], hand, normal) * MM)
        self._update_arm(view, hand)

    def _update_ghost(self, view: RunView) -> None:
        """The comparison run's hand (translucent) and its trail (dashed: every other segment)."""
        g = view.ghost
        show = g is not None and len(g.rows) > 0
        if self.ghost_hand.visible != show:
            self.ghost_hand.visible = show
            self.ghost_trail.visible = show
        if not show:
            return
        self.ghost_hand.position = g.rows[-1, _W] * MM
        seg = segments(_decimate(g.rows, TRAIL_POINTS)[:, _W] * MM)
        self.ghost_trail.points = seg[::2] if len(seg) > 1 else seg

    def _update_arm(self, view: RunView, hand_mm: np.ndarray) -> None:
        arm = self.arm_of(view.preset)
        if view.q is not None:
            q, ok = view.q, True
        else:  # point kinematics: show the arm reaching for the hand, warm-started
            q0 = self._q if self._q is not None else np.radians(np.asarray(view.preset.arm.home_deg))
            q, ok = arm.solve(hand_mm, q0)
            if not np.all(np.isfinite(q)):
                q, ok = np.radians(np.asarray(view.preset.arm.home_deg)), False
        self._q = q
        origins = arm.frames_world_mm(q)[:, :3, 3] * MM
        self.arm_links.points = segments(origins)
        if ok != self._arm_ok:  # colour says whether the IK reached the hand
            self._arm_ok = ok
            self.arm_links.colors = np.array(ARM_COLOR if ok else ARM_LOST_COLOR, np.uint8)
        self.arm_joints.points = origins.astype(np.float32)
