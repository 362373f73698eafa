"""The 3D scene's geometry, in numpy alone (no viser): the camera's pose and frustum, the target
on the hand's plane, the viewer's first view framed on the work space (projected bounding boxes),
the arm's pose over the floor for point kinematics. World = handeye_core's robot base frame in
mm; the scene is drawn in metres (``MM``)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from handeye_core.arm import Arm
from handeye_core.camera import Camera
from handeye_core.params import CameraParams, Preset
from handeye_core.plant import motion_plane_normal
from handeye_core.rotations import matrix_from_quat, quat_from_matrix
from handeye_core.scenarios import make_scenario

MM = 0.001  # scene metres per world millimetre

#: The flange is on the hand when the IK pose is within this of it, mm; further: out of reach.
REACH_TOL_MM = 2.0
#: The floor is this far under the lowest hand start or target point, where those go under the
#: arm's base (the base is then on a pedestal).
FLOOR_UNDER_PATH_MM = 50.0
#: Shoulder and elbow angles (deg) the point-kinematics IK also starts from, besides the arm's
#: home and the last pose: the pose shown is the one whose joints stay highest above the floor
#: (from home alone, the IK can put the elbow under the floor, through the table).
IK_SEEDS_DEG = tuple((s, e) for s in (-150.0, -120.0, -90.0, -60.0, -30.0)
                     for e in (-120.0, -60.0, 60.0, 120.0))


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


def follow_pose(arm: Arm, hand_mm: np.ndarray, last: np.ndarray | None, home: np.ndarray,
                floor_z_mm: float) -> np.ndarray:
    """The point-kinematics pose (rad) for the flange at ``hand_mm`` one frame on: the IK
    warm-started from the ``last`` pose (a smooth motion) while it reaches the hand with every
    joint above the floor at ``floor_z_mm``; else (no last pose, the hand lost, or the warm start
    carried a joint under the floor) :func:`ik_pose_over_floor` from every seed."""
    if last is not None:
        q, _ = arm.solve(hand_mm, last)
        if np.all(np.isfinite(q)):
            frames = arm.frames_world_mm(q)
            if (np.linalg.norm(frames[6, :3, 3] - hand_mm) <= REACH_TOL_MM
                    and frames[1:, 2, 3].min() > floor_z_mm):
                return q
    return ik_pose_over_floor(arm, hand_mm, home, floor_z_mm)[0]


def task_points_mm(preset: Preset, camera: Camera) -> tuple[np.ndarray, np.ndarray]:
    """(the hand's start, the target's path on the hand's plane), mm: where the run's hand goes
    (the path sampled at 200 times over the run)."""
    start = camera.back_project(preset.robot.start_px, preset.robot.start_depth_mm)
    t = np.linspace(0.0, preset.scenario.duration_s, 200)
    path = target_on_hand_plane(camera, make_scenario(preset.scenario).targets(t), start,
                                motion_plane_normal(preset.robot))
    return start, path


def floor_z_mm(preset: Preset, camera: Camera,
               task: tuple[np.ndarray, np.ndarray] | None = None) -> float:
    """The height of the scene's floor (mm): the arm's base, or :data:`FLOOR_UNDER_PATH_MM` under
    the lowest of the hand's start and the target's path where they go lower (the base then
    stands on a pedestal, so that no hand the run asks for is under the floor). ``task``: the
    :func:`task_points_mm` already computed."""
    start, path = task if task is not None else task_points_mm(preset, camera)
    low = min(float(start[2]), float(path[:, 2].min()))
    return min(float(preset.arm.base_position_mm[2]), low - FLOOR_UNDER_PATH_MM)


def start_pose(preset: Preset, arm: Arm, hand_mm: np.ndarray,
               floor_mm: float | None = None) -> np.ndarray:
    """The joint angles (rad) the scene shows the arm in at t = 0 with the hand at ``hand_mm``:
    a simulated arm's own start (its IK from home, as handeye_core.members packs it), in point
    kinematics :func:`ik_pose_over_floor` over the floor at ``floor_mm`` (default: the base)."""
    home = np.radians(np.asarray(preset.arm.home_deg))
    if preset.robot.kinematics == "point":
        floor = preset.arm.base_position_mm[2] if floor_mm is None else floor_mm
        return ik_pose_over_floor(arm, hand_mm, home, floor)[0]
    q, _ = arm.solve(hand_mm, home)
    return q if np.all(np.isfinite(q)) else home


def work_space_points_mm(preset: Preset, camera: Camera, arm: Arm) -> np.ndarray:
    """What the view must show (mm): the camera with its frustum and gizmo, the arm as it starts,
    the hand's start and the target path on the hand's plane (where the trails go)."""
    start, path_mm = task = task_points_mm(preset, camera)
    floor = floor_z_mm(preset, camera, task)
    pose = arm.frames_world_mm(start_pose(preset, arm, start, floor))[:, :3, 3]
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
