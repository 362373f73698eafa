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
from handeye_core.rotations import matrix_from_quat, quat_from_matrix
from handeye_core.scenarios import make_scenario
from handeye_core.trace import INDEX

from app.gui.widgets.notify import notify
from app.gui.widgets.ur5 import UR5View
from app.runtime.editor import PresetEditor
from app.runtime.runner import RunView

log = logging.getLogger(__name__)

MM = 0.001  # scene metres per world millimetre
HAND_COLOR = (40, 200, 255)
TARGET_COLOR = (255, 150, 30)
TRAIL_POINTS = 400  # points per 3D trail
COMPARED_COLOR = (190, 160, 255)  # the compared run (faded violet, dashed trail)
#: The floor: a dark slate plane under a lighter grid, so the silver arm stands out against it.
FLOOR_COLOR, CELL_COLOR, SECTION_COLOR = (74, 82, 96), (112, 120, 136), (150, 158, 172)
FRUSTUM_COLOR = (30, 30, 30)
#: The flange is on the hand when the IK pose is within this of it, mm; further: out of reach.
REACH_TOL_MM = 2.0
#: The floor is opaque enough to read as a floor, not so much that an arm pose dipping under it
#: (a simulated one can) disappears.
FLOOR_OPACITY = 0.8
#: Shoulder and elbow angles (deg) the point-kinematics IK also starts from, besides the arm's
#: home and the last pose: the pose shown is the one whose joints stay highest above the floor
#: (from home alone, the IK can put the elbow under the floor, through the table).
IK_SEEDS_DEG = tuple((s, e) for s in (-150.0, -120.0, -90.0, -60.0, -30.0)
                     for e in (-120.0, -60.0, 60.0, 120.0))

_W = [INDEX["w_x"], INDEX["w_y"], INDEX["w_z"]]
_REF = [INDEX["p_ref_x"], INDEX["p_ref_y"]]


def wxyz_of(R: np.ndarray) -> np.ndarray:
    """Quaternion (w, x, y, z) of a rotation matrix."""
    x, y, z, w = quat_from_matrix(R)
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
    R_cw = matrix_from_quat([x, y, z, w])
    centre = np.asarray(position_m, dtype=float) / MM
    if params.pose_form == "camera_in_world":
        rot, trans = R_cw, centre
    else:  # world_to_camera: P_cam = R W + t with R = R_cw^T, t = -R centre
        rot = R_cw.T
        trans = -rot @ centre
    from scipy.spatial.transform import Rotation  # 0.3 s to import: not at start-up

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


def mirrored(image: np.ndarray) -> np.ndarray:
    """The picture for the frustum: viser draws it on the face seen from in front of the camera
    (the back is dark), where an unflipped picture reads mirrored; flipped, it reads like the
    image view."""
    return np.ascontiguousarray(image[:, ::-1])


def target_on_hand_plane(cam: Camera, ref_px: np.ndarray, hand_mm: np.ndarray,
                         normal: np.ndarray) -> np.ndarray:
    """Where the hand must be for the camera to see it at ``ref_px`` (..., 2): the back-projection
    of the target onto the plane the hand moves in (through ``hand_mm``, unit ``normal``), mm.

    With a small image error the hand then sits on its target in 3D too. Rays almost parallel to
    that plane (a camera looking along it) would meet it far away: those fall back to the plane
    through the hand facing the camera.
    """
    ref = np.asarray(ref_px, dtype=float)
    on_plane = cam.back_project_to_plane(ref, hand_mm, normal)
    facing = cam.back_project_to_plane(ref, hand_mm, cam.R[2])
    rays = np.stack([ref[..., 0] / cam.fx, ref[..., 1] / cam.fy, np.ones(ref.shape[:-1])],
                    -1) @ cam.R
    cos = np.abs(rays @ normal) / np.linalg.norm(rays, axis=-1)
    # In front of the camera and not grazing the plane (about 3 degrees).
    ok = (cos > 0.05) & (((on_plane - cam.centre_mm) @ cam.R[2]) > 0.0)
    return np.where(ok[..., None], on_plane, facing)


def ring(radius: float, n: int = 32) -> np.ndarray:
    """A circle of ``radius`` in the local x-y plane as (n, 2, 3) float32 segments."""
    a = np.linspace(0.0, 2.0 * np.pi, n + 1)
    pts = np.stack([radius * np.cos(a), radius * np.sin(a), np.zeros_like(a)], axis=1)
    return segments(pts)


FOV_RAD = np.radians(50.0)  # the 3D view's vertical field of view
#: Where the default view and "Fit view" look from, relative to the camera's optical axis:
#: (along the axis, to its side, up). Over the camera's shoulder, so the image on the frustum
#: reads as the camera sees it and the work space lies beyond it, arranged the same way.
VIEW_FROM = (0.8, 0.9, 0.6)
#: The viewer's elevation above the floor, degrees: never edge-on to the ground nor straight
#: down on it, whatever way the camera looks (VIEW_FROM alone would put the viewer of a camera
#: looking down under the floor). At least half the camera's own downward tilt: over a camera
#: looking straight down, the viewer looks down steeply too, and the camera's height above the
#: work space does not stretch the picture.
ELEVATION_DEG = (22.0, 50.0)


def view_direction(optical_axis: np.ndarray) -> np.ndarray:
    """Unit vector from the work space towards the viewer (scene frame, z up)."""
    a = np.asarray(optical_axis, dtype=float)
    up = np.array([0.0, 0.0, 1.0])
    side = np.cross(up, a)
    if np.linalg.norm(side) < 1e-6:  # a camera looking straight down or up
        side = np.array([0.0, -1.0, 0.0])
    side /= np.linalg.norm(side)
    along, s, u = VIEW_FROM
    d = along * a + s * side + u * up
    d /= np.linalg.norm(d)
    horizontal = d - (d @ up) * up
    if np.linalg.norm(horizontal) < 1e-6:
        horizontal = side
    horizontal /= np.linalg.norm(horizontal)
    lo, hi = np.radians(ELEVATION_DEG)
    tilt = float(np.arcsin(np.clip(-(a @ up) / np.linalg.norm(a), -1.0, 1.0)))  # camera's, down
    e = float(np.clip(max(np.arcsin(np.clip(d @ up, -1.0, 1.0)), tilt / 2.0), lo, hi))
    return np.cos(e) * horizontal + np.sin(e) * up


@dataclass(frozen=True)
class Framing:
    """A viewer camera (metres, scene frame) that shows the whole work space."""

    position: np.ndarray
    look_at: np.ndarray
    fov: float = float(FOV_RAD)


#: The 3D view's canvas (CSS px) in a 1280 x 800 window, the smallest common laptop size: the
#: docked Live panel (420 px) and main panel (400 px) take the rest, measured in Chromium. A new
#: tab's view starts framed for it, and is framed again for its own canvas as soon as the tab
#: reports that canvas's size (SceneView.follow_canvas).
FRAME_FOR_PX = (452, 800)
#: A tab's view counts as the one framed for it while its camera is within this of where it
#: was put, m: further, the user has moved it, and it is left alone.
SAME_VIEW_M = 1e-4
#: The frustum's depth (camera centre to its picture) and the gizmo's size, m: about a tenth of
#: the camera's 1.5 m to the work space, so the camera reads as a camera in the cell and not as
#: the cell's biggest object.
FRUSTUM_DEPTH_M, GIZMO_SCALE_M = 0.15, 0.2
FILL = 0.82  # the work space's bounding box fills this fraction of the canvas (each way)


def _basis(direction: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(forward, right, up) of a viewer looking along -direction with +z up."""
    fwd = -np.asarray(direction, dtype=float)
    fwd /= np.linalg.norm(fwd)
    right = np.cross(fwd, [0.0, 0.0, 1.0])
    if np.linalg.norm(right) < 1e-9:
        right = np.array([1.0, 0.0, 0.0])
    right /= np.linalg.norm(right)
    return fwd, right, np.cross(right, fwd)


def project_ndc(points_m: np.ndarray, position: np.ndarray, look_at: np.ndarray, fov: float,
                aspect: float) -> np.ndarray:
    """Normalised device coordinates (N, 2) of scene points in a perspective view with +z up
    (three.js's camera, as viser's viewer uses it); points behind the viewer are NaN."""
    fwd, right, up = _basis(np.asarray(position) - np.asarray(look_at))
    rel = np.asarray(points_m, dtype=float) - position
    z = rel @ fwd
    t = np.tan(fov / 2.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.stack([(rel @ right) / (z * t * aspect), (rel @ up) / (z * t)], axis=1)
    out[z <= 1e-9] = np.nan
    return out


def framing(points_mm: np.ndarray, direction: np.ndarray,
            size_px: tuple[float, float] = FRAME_FOR_PX) -> Framing:
    """A camera looking along -``direction`` whose view of ``points_mm`` fills ``FILL`` of a 3D
    canvas of ``size_px`` (width, height; the canvas lies between the docked panels): as close as
    fits, shifted sideways so the points' bounding box is centred on the canvas."""
    p = np.asarray(points_mm, dtype=float) * MM
    p = p[np.isfinite(p).all(axis=1)]
    aspect = size_px[0] / size_px[1]
    x0, x1, y0, y1 = -FILL, FILL, -FILL, FILL
    fwd, right, up = _basis(direction)
    centre = (p.min(axis=0) + p.max(axis=0)) / 2.0
    radius = max(float(np.linalg.norm(p - centre, axis=1).max()), 0.2)
    distance = radius / np.sin(FOV_RAD / 2.0)
    shift = np.zeros(3)
    for _ in range(40):  # a few rounds converge: distance by the extent, shift by the centre
        look = centre + shift
        ndc = project_ndc(p, look - fwd * distance, look, FOV_RAD, aspect)
        lo, hi = np.nanmin(ndc, axis=0), np.nanmax(ndc, axis=0)
        scale = max((hi[0] - lo[0]) / (x1 - x0), (hi[1] - lo[1]) / (y1 - y0))
        t = np.tan(FOV_RAD / 2.0)
        # Shift so the bounding box's centre lands on the free area's centre (at the distance).
        dx = ((lo[0] + hi[0]) / 2.0 - (x0 + x1) / 2.0) * distance * t * aspect
        dy = ((lo[1] + hi[1]) / 2.0 - (y0 + y1) / 2.0) * distance * t
        shift = shift + dx * right + dy * up
        distance *= 0.5 + 0.5 * scale  # damped: perspective makes the extent not linear in it
        if abs(scale - 1.0) < 1e-3 and abs(dx) + abs(dy) < 1e-4:
            break
    look = centre + shift
    return Framing(look - fwd * distance, look)


@dataclass
class _AutoFrame:
    """One tab's automatic framing: the canvas size framed for, and whether it is still followed."""

    client: viser.ClientHandle
    size: tuple[int, int] | None = None
    following: bool = True


def ik_pose_over_floor(arm: Arm, hand_mm: np.ndarray, home: np.ndarray,
                       floor_z_mm: float) -> tuple[np.ndarray, bool]:
    """The arm's IK pose (Arm.solve) for the flange at ``hand_mm``: of the poses found from
    ``home`` and from :data:`IK_SEEDS_DEG` (base turned towards the hand), one that reaches it
    with its joints highest above the floor at ``floor_z_mm``; ``(q rad, reached)``. None
    reaching: the pose from ``home``, the closest the IK came."""
    rel = arm.base_rotation.T @ (np.asarray(hand_mm, float) - arm.base_position_mm)
    yaw = float(np.arctan2(rel[1], rel[0]))
    seeds = [np.asarray(home, float)]
    for shoulder, elbow in IK_SEEDS_DEG:
        for turn in (yaw, yaw + np.pi):  # the UR5's base faces -x of its frame at q1 = 0
            q = np.array(home, float)
            q[0], q[1], q[2] = turn, np.radians(shoulder), np.radians(elbow)
            seeds.append(q)
    best, best_clear, first = None, -np.inf, None
    for q0 in seeds:
        q, _ = arm.solve(hand_mm, q0)
        if not np.all(np.isfinite(q)):
            continue
        frames = arm.frames_world_mm(q)
        first = q if first is None else first
        if np.linalg.norm(frames[6, :3, 3] - hand_mm) > REACH_TOL_MM:
            continue
        clear = float(frames[1:, 2, 3].min()) - floor_z_mm
        if clear > best_clear + 1.0:  # a clear gain, else the earlier (nearer home) seed
            best, best_clear = q, clear
    if best is not None:
        return best, True
    return (first if first is not None else np.asarray(home, float)), False


def start_pose(preset: Preset, arm: Arm, hand_mm: np.ndarray) -> np.ndarray:
    """The joint angles (rad) the scene shows the arm in at t = 0 with the hand at ``hand_mm``:
    a simulated arm's own start (its IK from home, as handeye_core.members packs it), in point
    kinematics :func:`ik_pose_over_floor`."""
    home = np.radians(np.asarray(preset.arm.home_deg))
    if preset.robot.kinematics == "point":
        return ik_pose_over_floor(arm, hand_mm, home, preset.arm.base_position_mm[2])[0]
    q, _ = arm.solve(hand_mm, home)
    return q if np.all(np.isfinite(q)) else home


def work_space_points_mm(preset: Preset, camera: Camera, arm: Arm) -> np.ndarray:
    """What the view must show (mm): the camera with its frustum and gizmo, the arm as it starts,
    the hand's start and the target path on the hand's plane (where the trails go)."""
    start = camera.back_project(preset.robot.start_px, preset.robot.start_depth_mm)
    t = np.linspace(0.0, preset.scenario.duration_s, 200)
    path = make_scenario(preset.scenario).targets(t)
    path_mm = target_on_hand_plane(camera, path, start, motion_plane_normal(preset.robot))
    pose = arm.frames_world_mm(start_pose(preset, arm, start))[:, :3, 3]
    return np.vstack([camera_marks_mm(camera), start[None, :], path_mm, pose])


def frustum_scale(camera: Camera, depth_m: float = FRUSTUM_DEPTH_M) -> float:
    """viser's ``scale`` of a frustum ``depth_m`` deep: viser draws a frustum of the same volume
    at every field of view (its depth is ``scale / cbrt(tan(fov/2)^2 aspect / 3)``), so a
    narrow camera would get a long one."""
    t = np.tan(camera.fov_y_rad / 2.0)
    return float(depth_m * np.cbrt(t * t * frustum_aspect(camera) / 3.0))


def frustum_aspect(camera: Camera) -> float:
    """The frustum's width over height as the camera sees (pixels need not be square)."""
    return float((camera.width / camera.fx) / (camera.height / camera.fy))


def camera_marks_mm(camera: Camera) -> np.ndarray:
    """The camera's centre, its frustum's far corners and its gizmo's arrow tips, mm."""
    R_cw, centre = camera_pose(camera)
    z = FRUSTUM_DEPTH_M / MM
    hx, hy = camera.width / (2.0 * camera.fx) * z, camera.height / (2.0 * camera.fy) * z
    corners = np.array([[sx * hx, sy * hy, z] for sx in (-1, 1) for sy in (-1, 1)])
    tips = np.eye(3) * (GIZMO_SCALE_M / MM)
    return np.vstack([centre[None, :], centre + corners @ R_cw.T, centre + tips @ R_cw.T])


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
        base_z = preset.arm.base_position_mm[2] * MM
        self.grid = scene.add_grid("/ground", width=4.0, height=4.0, cell_size=0.1,
                                   section_size=0.5, position=(-0.5, 0.0, base_z),
                                   shadow_opacity=0.0, plane_color=FLOOR_COLOR,
                                   plane_opacity=FLOOR_OPACITY,
                                   cell_color=CELL_COLOR, section_color=SECTION_COLOR)
        scene.add_frame("/world", axes_length=0.15, axes_radius=0.004)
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
        empty = np.zeros((1, 2, 3), np.float32) + (hand * MM).astype(np.float32)
        self.hand_trail.points = empty
        self.target_trail.points = empty
        self._update_arm(preset, None, hand, restart=True)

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
        if len(rows) == 0:  # a new run (Load, Reset) that has not stepped yet
            if view.generation != self._generation:
                self._generation = view.generation
                self._show_start(preset)
            return
        self._generation = view.generation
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
        else:  # from the last pose (a smooth motion); a new run or a lost pose: every seed
            home = np.radians(np.asarray(preset.arm.home_deg))
            q = None
            if self._q is not None and not restart:
                q, _ = arm.solve(hand_mm, self._q)
                if (not np.all(np.isfinite(q))
                        or np.linalg.norm(arm.frames_world_mm(q)[6, :3, 3] - hand_mm)
                        > REACH_TOL_MM):
                    q = None
            if q is None:
                q = start_pose(preset, arm, hand_mm) if restart else ik_pose_over_floor(
                    arm, hand_mm, home, preset.arm.base_position_mm[2])[0]
        self._q = q
        frames = arm.frames_world_mm(q)
        self.reached = bool(np.linalg.norm(frames[6, :3, 3] - hand_mm) <= REACH_TOL_MM)
        self.arm.show(frames, self.reached, hand_mm)
