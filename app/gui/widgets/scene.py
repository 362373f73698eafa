"""The 3D scene: floor, the UR5 (widgets/ur5.py), hand and target with trails, camera frustum.

The hand is a cyan ball, the target an orange ring facing the camera (the image view's symbols)
drawn where the hand must be for the camera to see it on target: the target's back-projection onto
the plane the hand moves in (so the trails overlap when the image error is small),
the compared run a translucent violet ball. The arm is solid; in point kinematics (the hand
moves by itself) it stands in the pose its IK finds for the hand, flange on the hand, warm-started
from the last frame's pose, with red joints and a red gap line when the hand is out of its reach.

World = the robot base frame of handeye_core, in millimetres; the scene is drawn in metres
(``MM`` = 0.001), the unit viser's camera and grid expect. The camera frustum sits at the camera's
true pose (OpenCV axes, like handeye_core.camera) and shows the live image-plane view as its
image. It hangs under a transform gizmo: dragging the gizmo moves the camera of the running
simulation (the paper's point: the hand keeps tracking without recalibration).
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import viser

from handeye_core.arm import Arm
from handeye_core.camera import Camera
from handeye_core.params import ArmParams, CameraParams, Preset
from handeye_core.plant import motion_plane_normal
from handeye_core.scenarios import make_scenario
from handeye_core.trace import INDEX

from app.gui.widgets.notify import notify
from app.gui.widgets.scene_geometry import (camera_params_from_pose, camera_pose, _decimate,
                                            FRAME_FOR_PX, Framing, framing, frustum_aspect,
                                            floor_z_mm, follow_pose, frustum_scale,
                                            GIZMO_SCALE_M,
                                            mirrored, MM, REACH_TOL_MM, ring, SAME_VIEW_M,
                                            segments, start_pose, target_on_hand_plane,
                                            view_direction, work_space_points_mm, wxyz_of)
from app.gui.widgets.ur5 import UR5View
from app.runtime.editor import PresetEditor
from app.runtime.runner import RunView

log = logging.getLogger(__name__)

HAND_COLOR = (40, 200, 255)
TARGET_COLOR = (255, 150, 30)
TRAIL_POINTS = 400  # points per 3D trail
COMPARED_COLOR = (190, 160, 255)  # the compared run (faded violet, dashed trail)
#: The floor: a dark slate plane under a lighter grid, so the silver arm stands out against it.
FLOOR_COLOR, CELL_COLOR, SECTION_COLOR = (74, 82, 96), (112, 120, 136), (150, 158, 172)
FRUSTUM_COLOR = (30, 30, 30)
#: The pedestal the base stands on when the floor is under it (scene_geometry.floor_z_mm).
PEDESTAL_COLOR, PEDESTAL_M = (128, 132, 140), 0.18
#: The floor is opaque enough to read as a floor, not so much that an arm pose dipping under it
#: (a simulated one can) disappears.
FLOOR_OPACITY = 0.8

_W = [INDEX["w_x"], INDEX["w_y"], INDEX["w_z"]]
_REF = [INDEX["p_ref_x"], INDEX["p_ref_y"]]


@dataclass
class _AutoFrame:
    """One tab's automatic framing: the canvas size framed for, and whether it is still followed."""

    client: viser.ClientHandle
    size: tuple[int, int] | None = None
    following: bool = True



class SceneView:
    """Builds the scene once and updates it from a RunView.

    Threads: :meth:`update` runs in the render thread and is the only writer of the scene nodes
    and the cached camera / arm; callbacks (the gizmo, preset changes) only leave a request in a
    latest-wins mailbox under ``_lock``, which the next update carries out.
    """

    def __init__(self, server: viser.ViserServer, editor: PresetEditor, frustum_image: np.ndarray):
        self.server = server
        self.editor = editor
        self._lock = threading.Lock()  # guards _dragging and _pending_camera
        self._dragging = False
        self._pending_camera: CameraParams | None = None
        # Render thread only (and the constructor):
        self._arm_key: ArmParams | None = None
        self._arm: Arm | None = None
        self._q: np.ndarray | None = None
        self.reached = True  # the arm's pose reaches the hand (point kinematics: its IK)
        self._cam_key: CameraParams | None = None
        self._camera: Camera | None = None
        self._generation: int | None = None
        self._image: np.ndarray | None = None
        self._frames_lock = threading.Lock()  # guards _frames (camera callbacks of many tabs)
        self._frames: dict[int, _AutoFrame] = {}
        # Where tabs' views were put (any tab's: the viewer keeps its camera in the browser's
        # storage, so a new tab of the same browser can start where another was put).
        self._placed: list[np.ndarray] = []
        self._initial: list[np.ndarray] = []  # the initial camera's (kept however many fits)
        preset = editor.preset
        scene = server.scene
        scene.set_up_direction("+z")
        # No shadow pass: it doubles the cost of every frame in software WebGL (measured: a
        # browser without a GPU answers input in half the time), and the scene reads well without.
        scene.configure_default_lights(cast_shadow=False)
        self.grid = scene.add_grid("/ground", width=4.0, height=4.0, cell_size=0.1,
                                   section_size=0.5,
                                   position=(-0.5, 0.0, preset.arm.base_position_mm[2] * MM),
                                   shadow_opacity=0.0, plane_color=FLOOR_COLOR,
                                   plane_opacity=FLOOR_OPACITY,
                                   cell_color=CELL_COLOR, section_color=SECTION_COLOR)
        scene.add_frame("/world", axes_length=0.15, axes_radius=0.004)
        self.pedestal = scene.add_box("/pedestal", color=PEDESTAL_COLOR,
                                      dimensions=(PEDESTAL_M, PEDESTAL_M, 1.0), visible=False)
        self._floor_mm = float(preset.arm.base_position_mm[2])  # set for each run (_show_start)
        self.arm = UR5View(scene, "/arm", self.arm_of(preset).frames_world_mm(self._q))
        # Bigger than the flange disc (32 mm) it sits on, so it shows at the arm's tip.
        self.hand = scene.add_icosphere("/hand", radius=0.036, color=HAND_COLOR)
        self.target = scene.add_line_segments("/target", ring(0.035), colors=TARGET_COLOR,
                                              thickness=4.0, thickness_units="screen")
        self.target_dot = scene.add_icosphere("/target/dot", radius=0.008, color=TARGET_COLOR)
        self.hand_trail = scene.add_line_segments(
            "/hand_trail", np.zeros((1, 2, 3), np.float32), colors=HAND_COLOR, thickness=2.0,
            thickness_units="screen")
        self.target_trail = scene.add_line_segments(
            "/target_trail", np.zeros((1, 2, 3), np.float32), colors=TARGET_COLOR, thickness=2.0,
            thickness_units="screen")
        self.compared_hand = scene.add_icosphere("/compared/hand", radius=0.022,
                                                 color=COMPARED_COLOR, opacity=0.45, visible=False)
        self.compared_trail = scene.add_line_segments(
            "/compared/trail", np.zeros((1, 2, 3), np.float32), colors=COMPARED_COLOR,
            thickness=1.5, thickness_units="screen", visible=False)
        cam = self.camera_of(preset)
        R_cw, centre = camera_pose(cam)
        self.gizmo = scene.add_transform_controls(
            "/camera", scale=GIZMO_SCALE_M, wxyz=wxyz_of(R_cw), position=centre * MM)
        self.frustum = scene.add_camera_frustum(
            "/camera/frustum", fov=cam.fov_y_rad, aspect=frustum_aspect(cam),
            scale=frustum_scale(cam),
            thickness=0.004, image=mirrored(frustum_image), color=FRUSTUM_COLOR, jpeg_quality=85)
        self.gizmo.on_update(self._on_gizmo)
        editor.add_listener(self._on_preset)
        editor.add_load_listener(self._on_load)
        self._show_start(preset)

    # -- cached derived objects (render thread) ---------------------------------------------------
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

    def framing(self, preset: Preset, size_px: tuple[float, float] = FRAME_FOR_PX) -> Framing:
        """The viewer camera showing this preset's work space between the panels of a window of
        ``size_px`` (a pure function of the preset and the size)."""
        cam = Camera.from_params(preset.camera)
        return framing(work_space_points_mm(preset, cam, Arm.from_params(preset.arm)),
                       view_direction(cam.R[2]), size_px)

    def fit_view(self, client: viser.ClientHandle, preset: Preset) -> None:
        """Move one tab's 3D view so the camera, arm, hand and target are all in sight between
        the panels, for that tab's canvas size; the view then follows the canvas again
        (:meth:`follow_canvas`) until the user moves it."""
        size = (client.camera.image_width, client.camera.image_height)
        with self._frames_lock:
            auto = self._frames.setdefault(client.client_id, _AutoFrame(client))
            auto.following = True
            self._frame_tab(client, auto, preset, size)

    def follow_canvas(self, client: viser.ClientHandle, preset_of: Callable[[], Preset]) -> None:
        """Frame a connected tab's view for its own canvas now, and again whenever the canvas
        changes size (the panels dock a moment after the page opens; the window is resized), until
        the user moves the view. ``preset_of`` gives the on-screen preset."""
        with self._frames_lock:
            auto = self._frames.setdefault(client.client_id, _AutoFrame(client))
            self._remember(np.asarray(client.camera.position, dtype=float))  # its first view

        def on_camera(_cam: viser.CameraHandle) -> None:
            with self._frames_lock:
                # The camera's state now, read under the lock: a report handled on another
                # thread meanwhile must not be undone with the size it replaced.
                cam = client.camera
                size = (cam.image_width, cam.image_height)
                if not auto.following:
                    return
                if not any(np.abs(np.asarray(cam.position) - p).max() <= SAME_VIEW_M
                           for p in (*self._initial, *self._placed)):
                    auto.following = False  # the user moved it: theirs now
                    return
                if size != auto.size:
                    self._frame_tab(client, auto, preset_of(), size)

        client.camera.on_update(on_camera)
        on_camera(client.camera)

    def _frame_tab(self, client: viser.ClientHandle, auto: _AutoFrame, preset: Preset,
                   size: tuple[int, int]) -> None:
        """(under _frames_lock) Put the tab's camera at the framing for a canvas of ``size``."""
        auto.size = size
        f = self.framing(preset, size if min(size) > 0 else FRAME_FOR_PX)
        self._remember(np.asarray(f.position, dtype=float))
        with client.atomic():
            client.camera.up_direction = (0.0, 0.0, 1.0)
            client.camera.fov = f.fov
            client.camera.position = f.position
            client.camera.look_at = f.look_at

    def placed(self, position: np.ndarray) -> None:
        """``position`` (m) is a view the server put tabs at (the initial camera new tabs get):
        a tab reporting it has not been moved by its user."""
        with self._frames_lock:
            self._initial = [*self._initial[-3:], np.asarray(position, dtype=float)]

    def _remember(self, position: np.ndarray) -> None:
        """(under _frames_lock) A position a view was put at (the last few kept)."""
        self._placed = [*self._placed[-15:], position]

    def _on_load(self, _name: str) -> None:
        """Another preset was loaded: the views still framed automatically frame its work space
        (a view the user moved stays where it is)."""
        preset = self.editor.preset
        with self._frames_lock:
            for auto in self._frames.values():
                if auto.following:
                    self._frame_tab(auto.client, auto, preset, auto.size or FRAME_FOR_PX)

    def forget_tab(self, client_id: int) -> None:
        """A tab closed: drop its framing state."""
        with self._frames_lock:
            self._frames.pop(client_id, None)

    # -- requests from callbacks (any thread) -----------------------------------------------------
    def _on_gizmo(self, event: viser.TransformControlsEvent) -> None:
        phase = getattr(event, "phase", "update")
        with self._lock:
            self._dragging = phase in ("start", "update")
        if self.editor.is_syncing():
            return
        # The pose and the preset it edits are read inside the editor's lock: of two drags in
        # flight, the one applied last reads the newest pose (latest wins, as for the controls).
        with self.editor.lock:
            g = self.gizmo
            updates = camera_params_from_pose(self.editor.preset.camera, np.asarray(g.wxyz),
                                              np.asarray(g.position))
            problems = self.editor.change(updates)
        if problems:
            notify(event.client, "Refused: camera pose", "\n".join(problems), ok=False)

    def _on_preset(self, preset: Preset) -> None:
        """The camera may have changed elsewhere: the next update moves the gizmo to it."""
        with self._lock:
            self._pending_camera = preset.camera

    # -- per-frame update (render thread) ---------------------------------------------------------
    def _apply_camera(self) -> None:
        with self._lock:
            params, dragging = self._pending_camera, self._dragging
            if params is None or dragging:  # never pull the gizmo from under the user's mouse
                return
            self._pending_camera = None
        if params == self._cam_key and self._camera is not None:
            cam = self._camera
        else:
            self._cam_key, self._camera = params, Camera.from_params(params)
            cam = self._camera
        R_cw, centre = camera_pose(cam)
        self.gizmo.wxyz = wxyz_of(R_cw)
        self.gizmo.position = centre * MM
        self.frustum.fov = cam.fov_y_rad
        self.frustum.aspect = frustum_aspect(cam)
        self.frustum.scale = frustum_scale(cam)

    def _show_start(self, preset: Preset) -> None:
        """The state at t = 0 before the first step: hand at its start, no trails."""
        cam = self.camera_of(preset)
        hand = cam.back_project(preset.robot.start_px, preset.robot.start_depth_mm)
        ref = make_scenario(preset.scenario).target(0.0)
        target = target_on_hand_plane(cam, np.asarray([ref]), hand,
                                      motion_plane_normal(preset.robot))[0]
        self._place(cam, hand, target)
        self._place_floor(preset, cam)
        empty = np.zeros((1, 2, 3), np.float32) + (hand * MM).astype(np.float32)
        self.hand_trail.points = empty
        self.target_trail.points = empty
        self._update_arm(preset, None, hand, restart=True)

    def _place_floor(self, preset: Preset, cam: Camera) -> None:
        """The floor under the run's work space, and the pedestal from it up to the base."""
        self._floor_mm = floor_z_mm(preset, cam)
        base = np.asarray(preset.arm.base_position_mm, float)
        self.grid.position = (-0.5, 0.0, self._floor_mm * MM)
        height_m = (base[2] - self._floor_mm) * MM
        if height_m > 1e-3:
            self.pedestal.scale = (1.0, 1.0, height_m)
            self.pedestal.position = (base[0] * MM, base[1] * MM, (base[2] * MM - height_m / 2))
        self.pedestal.visible = height_m > 1e-3

    def _place(self, cam: Camera, hand_mm: np.ndarray, target_mm: np.ndarray) -> None:
        R_cw, _ = camera_pose(cam)
        self.hand.position = hand_mm * MM
        self.target.position = target_mm * MM
        self.target.wxyz = wxyz_of(R_cw)  # the ring faces the camera, as it sees the target

    def update(self, view: RunView, image: np.ndarray | None) -> None:
        """Move everything to the state in ``view``; ``image`` is the image-plane view (None:
        keep the frustum's picture)."""
        self._apply_camera()
        rows = view.rows
        preset = view.preset
        cam = self.camera_of(preset)
        if image is not None and image is not self._image:  # the same array again: not re-encoded
            self.frustum.image = mirrored(image)
            self._image = image
        self._update_compared(view)
        # A new run (Load, Reset) starts from its own start (its floor, its arm's start pose),
        # whether or not it has stepped by the time this thread sees it: a busy render thread can
        # miss its empty first view, and the arm would then go on from the old run's pose (by
        # continuity, another IK branch, for the whole run).
        if view.generation != self._generation:
            self._generation = view.generation
            self._show_start(preset)
        if len(rows) == 0:  # not stepped yet: the start is shown
            return
        hand = rows[-1, _W]
        normal = motion_plane_normal(preset.robot)  # the target on the plane the hand moves in
        target = target_on_hand_plane(cam, rows[-1, _REF], hand, normal)
        self._place(cam, hand, target)
        trail = _decimate(rows, TRAIL_POINTS)
        self.hand_trail.points = segments(trail[:, _W] * MM)
        self.target_trail.points = segments(
            target_on_hand_plane(cam, trail[:, _REF], hand, normal) * MM)
        self._update_arm(preset, view.q, hand)

    def _update_compared(self, view: RunView) -> None:
        """The compared run's hand (translucent) and its trail (dashed: every other segment)."""
        g = view.compared
        show = g is not None and len(g.rows) > 0
        if self.compared_hand.visible != show:
            self.compared_hand.visible = show
            self.compared_trail.visible = show
        if not show:
            return
        self.compared_hand.position = g.rows[-1, _W] * MM
        seg = segments(_decimate(g.rows, TRAIL_POINTS)[:, _W] * MM)
        self.compared_trail.points = seg[::2] if len(seg) > 1 else seg

    def _update_arm(self, preset: Preset, q_sim: np.ndarray | None, hand_mm: np.ndarray,
                    restart: bool = False) -> None:
        """Pose the arm: the run's joint angles (arm, mujoco: the MuJoCo arm's FK is arm.py's,
        tests/test_mujoco.py), else (point) the IK pose for the hand, warm-started."""
        arm = self.arm_of(preset)
        if q_sim is not None:
            q = q_sim
        elif restart:
            q = start_pose(preset, arm, hand_mm, self._floor_mm)
        else:
            q = follow_pose(arm, hand_mm, self._q, np.radians(np.asarray(preset.arm.home_deg)),
                            self._floor_mm)
        self._q = q
        frames = arm.frames_world_mm(q)
        self.reached = bool(np.linalg.norm(frames[6, :3, 3] - hand_mm) <= REACH_TOL_MM)
        self.arm.show(frames, self.reached, hand_mm)
