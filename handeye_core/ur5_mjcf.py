"""The UR5 as a MuJoCo model (MJCF text), generated from arm.py's DH table.

Nothing here imports MuJoCo: :func:`mjcf` writes the XML that mujoco_plant.py compiles. The
kinematics come from :data:`arm.UR5_A_M`, :data:`arm.UR5_D_M` and :data:`arm.UR5_ALPHA_RAD`
(written once, there): body i carries joint i, a hinge about its own z axis at its origin, which
is DH frame i-1; its child sits at ``Tz(d_i) Tx(a_i) Rx(alpha_i)``, so at every q body i's frame
is arm.fk_frames(q)[i-1] rotated by q_i about z, and the ``flange`` site is DH frame 6.

Dynamics, **assumed** (stated here, not identified on a real arm):

- link masses: UR's published ones as roboticstoolbox-python's ``models.DH.UR5`` lists them
  (:data:`LINK_MASS_KG`), at its published centres of mass (:data:`LINK_COM_M`, in DH frame i);
- inertias: those of each link's capsule (solid, uniform, the link's mass; radius
  :data:`LINK_RADIUS_M`, axis along the link's DH offset) about that centre of mass;
- joint limits +-2 pi (arm.JOINT_LIMITS_RAD), viscous damping :data:`JOINT_DAMPING` N m s/rad and
  armature (the gearbox's reflected rotor inertia) :data:`ARMATURE_KG_M2` kg m^2 per joint;
- gravity compensated by the controller (MuJoCo's body ``gravcomp``), as a UR's controller does
  from its own model; Coriolis and inertia coupling are not compensated;
- no collisions (contacts are off: the arm is a moving obstacle for the camera only).

The capsules drawn are the same, except the wrist's (link 6), which stops short of the marker so
as not to enclose it (its inertia is still the full capsule's).

Each joint has a velocity servo (a MuJoCo ``velocity`` actuator); its gain is set from the servo
bandwidth once the model is compiled (mujoco_plant.py). The scene: a floor at the base, two
lights, the camera of the preset (pinhole intrinsics fx, fy at the image size) and the hand
marker, a sphere of ``marker.size_mm`` centred on the flange (a sphere looks like the image
mode's disc from every side).
"""

from __future__ import annotations

import math

import numpy as np

from .arm import JOINT_LIMITS_RAD, UR5_A_M, UR5_ALPHA_RAD, UR5_D_M
from .camera import Camera
from .params import Preset
from .rotations import from_euler

#: Link masses [kg] (roboticstoolbox-python models.DH.UR5, after UR's published parameters).
LINK_MASS_KG: tuple[float, ...] = (3.7000, 8.3930, 2.33, 1.2190, 1.2190, 0.1897)
#: Centres of mass [m] in DH frame i (the same source).
LINK_COM_M: tuple[tuple[float, float, float], ...] = (
    (0.0, -0.02561, 0.00193), (0.2125, 0.0, 0.11336), (0.15, 0.0, 0.0265),
    (0.0, -0.0018, 0.01634), (0.0, -0.0018, 0.01634), (0.0, 0.0, -0.001159))
#: Capsule radii [m] of the six links (assumed, from the UR5's outline).
LINK_RADIUS_M: tuple[float, ...] = (0.060, 0.055, 0.045, 0.040, 0.040, 0.035)
#: Viscous joint damping [N m s/rad] (assumed).
JOINT_DAMPING: tuple[float, ...] = (2.0, 2.0, 1.0, 0.5, 0.5, 0.5)
#: Armature: the gearbox's reflected rotor inertia [kg m^2] (assumed, harmonic drives of ratio
#: about 100 on UR's size 3 / size 1 motors).
ARMATURE_KG_M2: tuple[float, ...] = (0.4, 0.4, 0.2, 0.05, 0.05, 0.05)
FLOOR_RGBA = (0.08, 0.08, 0.09, 1.0)  # dark, so the marker stands out to the detector
ARM_RGBA = (0.10, 0.13, 0.16, 1.0)
JOINT_NAMES = tuple(f"joint{i + 1}" for i in range(6))


def _fmt(v) -> str:
    return " ".join(repr(float(x)) for x in np.ravel(v))


def _quat(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of a rotation matrix (Shepperd's method)."""
    t = np.trace(R)
    if t > 0.0:
        s = 2.0 * math.sqrt(t + 1.0)
        q = (0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s)
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(1.0 + R[i, i] - R[j, j] - R[k, k])
        q = [0.0, 0.0, 0.0, 0.0]
        q[0] = (R[k, j] - R[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (R[j, i] + R[i, j]) / s
        q[1 + k] = (R[k, i] + R[i, k]) / s
    qa = np.array(q)
    return qa / np.linalg.norm(qa)


def link_offset(i: int) -> np.ndarray:
    """Tz(d_i) Tx(a_i) Rx(alpha_i): DH frame i in body i's frame (4, 4), metres."""
    ca, sa = math.cos(UR5_ALPHA_RAD[i]), math.sin(UR5_ALPHA_RAD[i])
    return np.array([[1.0, 0.0, 0.0, UR5_A_M[i]], [0.0, ca, -sa, 0.0], [0.0, sa, ca, UR5_D_M[i]],
                     [0.0, 0.0, 0.0, 1.0]])


def capsule_inertia(mass: float, radius: float, length: float) -> np.ndarray:
    """Inertia [kg m^2] of a solid capsule about its centroid, axis along z (3, 3): a cylinder of
    ``length`` and two hemispherical caps of ``radius``, mass split by volume."""
    vc, vs = math.pi * radius**2 * length, 4.0 / 3.0 * math.pi * radius**3
    mc, ms = mass * vc / (vc + vs), mass * vs / (vc + vs)
    axial = mc * radius**2 / 2.0 + ms * 2.0 * radius**2 / 5.0
    trans = (mc * (length**2 / 12.0 + radius**2 / 4.0)
             + ms * (2.0 * radius**2 / 5.0 + length**2 / 4.0 + 3.0 * length * radius / 8.0))
    return np.diag([trans, trans, axial])


def link_inertial(i: int) -> tuple[np.ndarray, np.ndarray]:
    """Link i's centre of mass in body i's frame [m] and its inertia about it [kg m^2] (3, 3):
    its capsule's, from body i's origin to DH frame i's, moved to the published centre of mass
    (parallel axes)."""
    T = link_offset(i)
    com = T[:3, :3] @ np.asarray(LINK_COM_M[i]) + T[:3, 3]
    end = np.array([UR5_A_M[i], 0.0, UR5_D_M[i]])  # DH frame i's origin in body i
    length = float(np.linalg.norm(end))
    axis = end / length
    # a rotation taking z to the capsule's axis
    ref = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(ref, axis)
    x /= np.linalg.norm(x)
    R = np.column_stack([x, np.cross(axis, x), axis])
    m = LINK_MASS_KG[i]
    inertia = R @ capsule_inertia(m, LINK_RADIUS_M[i], length) @ R.T
    r = end / 2.0 - com  # capsule centroid relative to the centre of mass
    inertia = inertia + m * (float(r @ r) * np.eye(3) - np.outer(r, r))
    return com, inertia


def camera_xml(cam: Camera, name: str = "eye") -> str:
    """The preset's pinhole camera as an MJCF camera (fixed in the world, metres).

    handeye's camera frame has z forward and y down (P_cam = R W + t); MuJoCo's looks down -z
    with y up, so its axes in the world are R's rows 0, -1, -2."""
    centre = -cam.R.T @ cam.t / 1000.0
    xyaxes = np.concatenate([cam.R[0], -cam.R[1]])
    # intrinsics by focal length in pixels; sensorsize only fixes the unit (1 px = 1 um)
    w, h = cam.width, cam.height
    return (f'<camera name="{name}" pos="{_fmt(centre)}" xyaxes="{_fmt(xyaxes)}" '
            f'focalpixel="{cam.fx!r} {cam.fy!r}" resolution="{w} {h}" '
            f'sensorsize="{w * 1e-6!r} {h * 1e-6!r}"/>')


def mjcf(preset: Preset) -> str:
    """The MJCF of the preset's UR5 ([arm] placement), camera, marker and floor."""
    arm = preset.arm
    base_pos = np.asarray(arm.base_position_mm) / 1000.0
    base_quat = _quat(from_euler("xyz", np.asarray(arm.base_rpy_deg, dtype=float)))
    cam = Camera.from_params(preset.camera)
    w, h = cam.width, cam.height
    lo, hi = (float(x) for x in JOINT_LIMITS_RAD[0])
    bodies = ""
    close = ""
    marker_r = preset.marker.size_mm / 2000.0
    for i in range(6):
        com, inertia = link_inertial(i)
        end = np.array([UR5_A_M[i], 0.0, UR5_D_M[i]])
        T = link_offset(i)
        full = [inertia[0, 0], inertia[1, 1], inertia[2, 2], inertia[0, 1], inertia[0, 2],
                inertia[1, 2]]
        pos = base_pos if i == 0 else link_offset(i - 1)[:3, 3]
        quat = base_quat if i == 0 else _quat(link_offset(i - 1)[:3, :3])
        tip = end
        if i == 5:  # the wrist's capsule stops short of the marker, which it would enclose
            length = float(np.linalg.norm(end))
            tip = end * max(0.0, length - LINK_RADIUS_M[i] - marker_r) / length
        bodies += (
            f'<body name="link{i + 1}" pos="{_fmt(pos)}" quat="{_fmt(quat)}" gravcomp="1">'
            f'<joint name="{JOINT_NAMES[i]}" axis="0 0 1" range="{lo!r} {hi!r}" limited="true" '
            f'damping="{JOINT_DAMPING[i]!r}" armature="{ARMATURE_KG_M2[i]!r}"/>'
            f'<inertial pos="{_fmt(com)}" mass="{LINK_MASS_KG[i]!r}" fullinertia="{_fmt(full)}"/>'
            f'<geom type="capsule" fromto="0 0 0 {_fmt(tip)}" size="{LINK_RADIUS_M[i]!r}" '
            f'material="arm"/>')
        close += "</body>"
        if i == 5:
            bodies += (f'<site name="flange" pos="{_fmt(T[:3, 3])}" quat="{_fmt(_quat(T[:3, :3]))}"/>'
                       f'<geom name="marker" type="sphere" pos="{_fmt(T[:3, 3])}" '
                       f'size="{marker_r!r}" material="marker"/>')
    level = preset.marker.level / 255.0
    actuators = "".join(f'<velocity name="servo{i + 1}" joint="{JOINT_NAMES[i]}" kv="1"/>'
                        for i in range(6))
    return f"""<mujoco model="handeye-ur5">
  <compiler angle="radian" inertiafromgeom="false"/>
  <option timestep="{preset.mujoco.timestep_s!r}" integrator="implicitfast">
    <flag contact="disable" autoreset="disable"/>
  </option>
  <visual>
    <global offwidth="{w}" offheight="{h}"/>
    <headlight ambient="0.15 0.15 0.15" diffuse="0.3 0.3 0.3" specular="0 0 0"/>
    <map znear="0.01" zfar="50"/>
  </visual>
  <asset>
    <material name="arm" rgba="{_fmt(ARM_RGBA)}" specular="0.1" shininess="0.2"/>
    <material name="floor" rgba="{_fmt(FLOOR_RGBA)}" specular="0" reflectance="0"/>
    <material name="marker" rgba="{level!r} {level!r} {level!r} 1" emission="0.6" specular="0"/>
  </asset>
  <worldbody>
    <light name="key" directional="true" pos="0 0 3" dir="0.3 0.2 -1" diffuse="0.5 0.5 0.5"
           specular="0 0 0"/>
    <geom name="floor" type="plane" pos="{_fmt(base_pos)}" size="5 5 0.1" material="floor"
          contype="0" conaffinity="0"/>
    {camera_xml(cam)}
    {bodies}{close}
  </worldbody>
  <actuator>{actuators}</actuator>
</mujoco>
"""
