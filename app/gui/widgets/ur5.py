"""The UR5 drawn as a UR5: joint housings and link tubes from its published dimensions.

The geometry is the model's own: the links join the origins of the standard DH frames the
simulation uses (handeye_core.arm: d1 = 89.159, a2 = -425, a3 = -392.25, d4 = 109.15,
d5 = 94.65, d6 = 82.3 mm), and each joint housing is a cylinder on its joint's axis (z of the DH
frame before it). The radii are Universal Robots' published sizes (UR5 data sheet: base 149 mm
across; size-3 joints for base, shoulder and elbow, size-1 for the wrists; the upper arm and
forearm tubes about 85 and 75 mm across). Colours are UR's: light-blue joint caps on silver
aluminium, a dark tool flange.

One batched mesh (a unit cylinder, one instance per housing and per link) is updated per frame,
so the arm costs one scene message. In point kinematics the arm is a pose shown, not simulated:
it is drawn pale, thin and translucent (the "ghost"), clearly not the simulated robot.
"""

from __future__ import annotations

import numpy as np
import viser

from handeye_core.rotations import quat_from_matrix

MM = 0.001
#: Joint housings (radius, length) mm: base, shoulder, elbow (size 3), wrists 1-3 (size 1).
HOUSINGS_MM = ((75.0, 150.0), (60.0, 135.0), (60.0, 120.0), (45.0, 95.0), (45.0, 95.0),
               (45.0, 90.0))
#: Link tubes (radius mm) between consecutive DH frame origins 0-1 .. 5-6.
LINK_RADII_MM = (62.0, 42.5, 37.5, 40.0, 40.0, 32.0)
SILVER = (205, 208, 214)
UR_BLUE = (92, 155, 214)
FLANGE = (55, 58, 66)
GHOST = (190, 196, 210)
LOST = (200, 80, 80)  # the IK cannot reach the hand (point kinematics)
GHOST_SCALE = 0.35  # a ghost's radii, as a fraction of the real ones
GHOST_OPACITY = 0.35


def unit_cylinder(n: int = 20) -> tuple[np.ndarray, np.ndarray]:
    """A closed cylinder of radius 1 along z from -0.5 to 0.5: (vertices, faces)."""
    a = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    ring = np.stack([np.cos(a), np.sin(a)], axis=1)
    v = np.vstack([np.c_[ring, np.full(n, -0.5)], np.c_[ring, np.full(n, 0.5)],
                   [[0.0, 0.0, -0.5], [0.0, 0.0, 0.5]]])
    faces = []
    for i in range(n):
        j = (i + 1) % n
        faces += [(i, j, n + j), (i, n + j, n + i), (2 * n, j, i), (2 * n + 1, n + i, n + j)]
    return v.astype(np.float32), np.asarray(faces, np.uint32)


def _wxyz_z_to(axis: np.ndarray) -> np.ndarray:
    """Quaternion (w, x, y, z) turning +z onto the unit vector ``axis``."""
    z = np.array([0.0, 0.0, 1.0])
    a = axis / np.linalg.norm(axis)
    c = float(z @ a)
    if c < -1.0 + 1e-9:
        return np.array([0.0, 1.0, 0.0, 0.0])
    x, y, zz = np.cross(z, a)
    q = np.array([1.0 + c, x, y, zz])
    return q / np.linalg.norm(q)


def arm_instances(frames_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(wxyz (N, 4), positions m (N, 3), scales (N, 3) m, colours (N, 3)) of the housings and links
    of an arm whose 7 DH frames (world, mm) are ``frames_mm`` (arm.Arm.frames_world_mm)."""
    wxyz, pos, scale, colour = [], [], [], []
    for i, (r, length) in enumerate(HOUSINGS_MM):  # joint i+1 turns about z of frame i
        f = frames_mm[i]
        R = f[:3, :3]
        x, y, z, w = quat_from_matrix(R)
        wxyz.append((w, x, y, z))
        pos.append(f[:3, 3] * MM)
        scale.append((r * MM, r * MM, length * MM))
        colour.append(UR_BLUE)
    origins = frames_mm[:, :3, 3]
    for i, r in enumerate(LINK_RADII_MM):
        a, b = origins[i], origins[i + 1]
        d = b - a
        length = float(np.linalg.norm(d))
        wxyz.append(_wxyz_z_to(d) if length > 1e-9 else (1.0, 0.0, 0.0, 0.0))
        pos.append((a + b) / 2.0 * MM)
        scale.append((r * MM, r * MM, length * MM))
        colour.append(SILVER)
    tip = frames_mm[6]  # the tool flange: a dark disc on the last axis
    x, y, z, w = quat_from_matrix(tip[:3, :3])
    wxyz.append((w, x, y, z))
    pos.append(tip[:3, 3] * MM)
    scale.append((32.0 * MM, 32.0 * MM, 12.0 * MM))
    colour.append(FLANGE)
    return (np.asarray(wxyz, np.float32), np.asarray(pos, np.float32),
            np.asarray(scale, np.float32), np.asarray(colour, np.uint8))


class UR5View:
    """The arm's scene node; :meth:`show` poses it (render thread only)."""

    def __init__(self, scene: viser.SceneApi, name: str, frames_mm: np.ndarray):
        v, f = unit_cylinder()
        q, p, s, c = arm_instances(frames_mm)
        self._style: tuple[bool, bool] | None = None
        self.node = scene.add_batched_meshes_simple(
            name, v, f, batched_wxyzs=q, batched_positions=p, batched_scales=s,
            batched_colors=c, lod="off", cast_shadow=False, receive_shadow=False)

    def show(self, frames_mm: np.ndarray, simulated: bool, reached: bool) -> None:
        """Pose the arm at ``frames_mm``: solid UR colours when simulated, else the ghost (red
        when the IK pose does not reach the hand)."""
        q, p, s, c = arm_instances(frames_mm)
        if not simulated:
            s = s * np.array([GHOST_SCALE, GHOST_SCALE, 1.0], np.float32)
            c = np.tile(np.asarray(GHOST if reached else LOST, np.uint8), (len(c), 1))
        style = (simulated, reached)
        if style != self._style:
            self._style = style
            self.node.batched_colors = c
            self.node.opacity = None if simulated else GHOST_OPACITY
        self.node.batched_wxyzs = q
        self.node.batched_positions = p
        self.node.batched_scales = s
