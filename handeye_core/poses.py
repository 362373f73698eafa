"""Camera poses of the robustness study: where the camera of each pose is, and when it sees.

What a pose is. The preset's camera looks at its work space; the *pivot* is the point on its
optical axis at the depth the hand starts at (``robot.start_depth_mm``: for the shipped presets
the hand starts there, at the image centre). A pose of the grid is that camera moved on a sphere
around the pivot, still looking at it, like a camera on a pan-tilt head swung around the work:

- ``yaw_deg``: rotation about the camera's own image-y axis (image down; for the shipped circle
  presets this is nearly the world's vertical, so yaw swings the camera left/right around the
  work). Positive yaw turns the optical axis toward the image's +x (right); the camera centre goes
  the other way around the pivot.
- ``pitch_deg``: then rotation about the camera's own (new) image-x axis. Positive pitch turns the
  optical axis toward the image's -y (up); the camera centre moves down around the pivot.
- ``distance_mm``: the camera centre's distance from the pivot along the (new) optical axis; the
  nominal one is the preset's ``robot.start_depth_mm``.

Why not add the offsets to ``camera.euler_deg``: with the shipped ``world_to_camera`` form
(P_cam = R W + T) the translation T is in camera axes, so changing an angle also moves the camera
centre through space, and what each angle does depends on the sequence: for paper-simulation
(ZYX, R = Rz(psi) Ry(theta) Rx(phi)) +10 degrees on psi only rolls the image about the optical
axis, while +10 on theta turns the optical axis by 10 degrees and moves the camera centre by
261 mm, away from the work. A "yaw" would mean something else for every sequence and pose form. The
offsets here are defined in the camera's own frame and written back into the preset in its own
``euler_seq`` and ``pose_form``. The hand starts at the same point of the world as in the preset
(its ``start_px`` / ``start_depth_mm`` are re-expressed in the moved camera); the target stays
what the preset says, in image coordinates.

The nominal pose (0, 0, nominal distance) leaves the preset's camera untouched, so that row is the
preset's own run, bit for bit.

Poses out of view. A pose where the camera does not see the hand at the start, or does not see
the whole target path, is no test of the controller: a real camera would have nothing to servo on
(the simulation measures the hand wherever it is). Such a pose is flagged *out of view*
(:func:`view_problem`, the one rule): the hand's start, projected by the moved camera
(``Camera.project``), must be in front of it and inside the image (|x| <= width / 2, |y| <= height
/ 2, image coordinates from the centre), and so must every target position over the run (the
target is given in image coordinates, so that part depends on the preset, not on the pose). The
runs of such a pose are still run and written (column ``in_view`` false, the reason in
``problem``), but the pose counts apart: not as caught nor as failed, and not in the RMS figures.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from .camera import IN_FRONT_MM, Camera
from .errors import PresetError, Problem
from .params import Preset
from .rotations import from_euler
from .scenario_kinds import facts as scenario_facts
from .scenarios import make_scenario


#: The widest camera swing a pose grid takes, either way, deg (past it the poses repeat).
ANGLE_MAX_DEG = 180.0
#: The farthest camera a pose grid takes, mm: farther, the hand is a sub-pixel dot.
DISTANCE_MAX_MM = 1e6


#: The arguments of a pose grid's jobs (study, tune over poses) that are not preset keys, and
#: the command-line flag of each: a Problem names the field, its caller words it.
FLAGS: dict[str, str] = {"yaw": "--yaw", "pitch": "--pitch", "distance_mm": "--distance-mm",
                         "seeds": "--seeds", "duration_s": "--duration", "poses": "--over-poses"}


def grid_problem(field: str, value: str, rule: str, allow: str = "") -> Problem:
    """A refused argument of a pose grid's job (a field of :data:`FLAGS`)."""
    return Problem(field, value, rule, FLAGS[field], allow)


@dataclass(frozen=True)
class Range:
    """N values from A to B (both included): a study axis from ``A:B:N``."""

    field: str  # a field of FLAGS: "yaw", "pitch", "distance_mm"
    values: tuple[float, ...]


def parse_range(field: str, spec: str) -> Range:
    """``A:B:N`` into a Range (PresetError with the Problem of ``field`` if bad)."""
    parts = spec.strip().split(":")
    bad = PresetError([grid_problem(field, spec, "must be A:B:N (N values from A to B, "
                                                 "e.g. -30:30:7)")])
    if len(parts) != 3:
        raise bad
    try:
        a, b, n = float(parts[0]), float(parts[1]), int(parts[2])
    except ValueError:
        raise bad from None
    if not math.isfinite(b - a) or n < 1 or n > 1000:  # b - a: NaN or inf when either is
        raise PresetError([grid_problem(field, spec,
                                        "A, B and B - A must be finite and 1 <= N <= 1000")])
    values = np.array([a]) if n == 1 else np.linspace(a, b, n)
    return Range(field, tuple(float(v) for v in values))


@dataclass(frozen=True)
class Pose:
    """A camera pose of the study grid (see this module's docstring)."""

    yaw_deg: float
    pitch_deg: float
    distance_mm: float


def nominal_distance(preset: Preset) -> float:
    """The nominal camera-to-pivot distance: the depth of the hand's start, mm."""
    return float(preset.robot.start_depth_mm)


def is_nominal(preset: Preset, pose: Pose) -> bool:
    return pose.yaw_deg == 0.0 and pose.pitch_deg == 0.0 and \
        pose.distance_mm == nominal_distance(preset)


def moved_camera(preset: Preset, pose: Pose) -> Camera:
    """The preset's camera moved to ``pose`` around its pivot (this module's docstring)."""
    cam = Camera.from_params(preset.camera)
    if is_nominal(preset, pose):
        return cam
    d0 = nominal_distance(preset)
    pivot = cam.centre_mm + d0 * cam.R[2]  # R's rows are the camera axes in the world
    # Camera-to-world rotation, then the head turns about its own y (yaw) and new x (pitch).
    turn = from_euler("YX", [pose.yaw_deg, pose.pitch_deg])
    m = cam.R.T @ turn
    R = m.T
    centre = pivot - pose.distance_mm * R[2]
    return Camera(R=R, t=-R @ centre, fx=cam.fx, fy=cam.fy, width=cam.width, height=cam.height)


def hand_start(preset: Preset) -> np.ndarray:
    """The hand's start in the world (mm): where the preset's camera sees it at the start."""
    nominal = Camera.from_params(preset.camera)
    return nominal.back_project(preset.robot.start_px, preset.robot.start_depth_mm)


def in_image(cam: Camera, px: np.ndarray) -> np.ndarray:
    """Whether image points (..., 2) px lie inside the camera's image (edges included)."""
    px = np.asarray(px, dtype=float)
    return (np.abs(px[..., 0]) <= cam.width / 2) & (np.abs(px[..., 1]) <= cam.height / 2)


#: Most target positions sampled over a run for the view rule (evenly in time, plus every step).
TARGET_SAMPLES = 2001


def target_problem(preset: Preset, duration_s: float | None = None) -> str:
    """Why the target path leaves the image over the run ("" when it does not); the target is in
    image coordinates, so this does not depend on the camera's pose."""
    sc = preset.scenario
    length = float(duration_s if duration_s is not None else sc.duration_s)
    times = np.linspace(0.0, length, TARGET_SAMPLES)
    if scenario_facts(sc.kind).waypoints:  # sampled at every jump too
        times = np.concatenate([times, [w.t_s for w in sc.steps.waypoints if w.t_s <= length]])
    path = make_scenario(sc).targets(times)
    cam = Camera.from_params(preset.camera)
    out = ~in_image(cam, path)
    if not out.any():
        return ""
    k = int(np.argmax(out))
    return (f"the target leaves the {cam.width} x {cam.height} px image (at t = {times[k]:.3g} s, "
            f"({int(round(path[k, 0]))}, {int(round(path[k, 1]))}) px)")


def hand_problem(preset: Preset, pose: Pose) -> str:
    """Why the camera at ``pose`` does not see the hand at the start ("" when it does)."""
    cam = moved_camera(preset, pose)
    start = hand_start(preset)
    if not float(cam.to_camera(start)[2]) > IN_FRONT_MM:  # the kernel's rule
        return "the hand starts behind the camera"
    px = cam.project(start)
    if not bool(in_image(cam, px)):
        return (f"the hand starts outside the {cam.width} x {cam.height} px image, at "
                f"({int(round(px[0]))}, {int(round(px[1]))}) px")  # no "-0"
    return ""


def view_problem(preset: Preset, pose: Pose, duration_s: float | None = None,
                 target: str | None = None) -> str:
    """The out-of-view rule (module docstring): "" when the camera at ``pose`` sees the hand at the
    start and the whole target path, else why not. ``target``: target_problem's answer, when the
    caller has it already (it is the same for every pose of a preset)."""
    hand = hand_problem(preset, pose)
    if target is None:
        target = target_problem(preset, duration_s)
    return "; ".join(t for t in (hand, target) if t)


def camera_overrides(preset: Preset, pose: Pose) -> dict[str, Any]:
    """Dotted-key overrides that put the preset's camera at ``pose`` and keep the hand's start
    where it is in the world; empty for the nominal pose."""
    if is_nominal(preset, pose):
        return {}
    p = preset.camera
    start = hand_start(preset)
    cam = moved_camera(preset, pose)
    if p.pose_form == "world_to_camera":
        rot, trans = cam.R, cam.t
    else:  # orientation and centre of the camera in the world
        rot, trans = cam.R.T, cam.centre_mm
    from scipy.spatial.transform import Rotation  # 0.3 s to import: only where angles are read

    angles = Rotation.from_matrix(rot).as_euler(p.euler_seq, degrees=True)
    depth = float(cam.to_camera(start)[2])
    if not depth > IN_FRONT_MM:
        raise PresetError([f"pose yaw {pose.yaw_deg:g}, pitch {pose.pitch_deg:g}, distance "
                           f"{pose.distance_mm:g} mm: the hand's start is behind the camera"])
    px = cam.project(start)
    return {
        "camera.euler_deg": [float(a) for a in angles],
        "camera.translation_mm": [float(v) for v in trans],
        "robot.start_px": [float(px[0]), float(px[1])],
        "robot.start_depth_mm": depth,
    }
