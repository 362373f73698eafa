"""The UR5 drawn as a UR5: joint housings and link tubes from its published dimensions.

The geometry is the model's own: the links join the origins of the DH frames the simulation
uses (handeye_core.arm's table, through ``Arm.frames_world_mm``), and each joint housing is a
cylinder on its joint's axis (z of the DH frame before it). The radii are Universal Robots'
published sizes (UR5 data sheet: base 149 mm across; size-3 joints for base, shoulder and elbow,
size-1 for the wrists; the upper arm and forearm tubes about 85 and 75 mm across). Colours are
UR's, a shade darker: light-blue joint caps on silver aluminium, a dark tool flange.

One batched mesh (a unit cylinder, one instance per housing and per link) is updated per frame,
so the arm costs one scene message. The arm is drawn solid in every kinematics: simulated (arm,
mujoco) it shows the run's joint angles; in point kinematics the pose the arm's IK finds for the
hand (flange on the hand). A pose that cannot reach the hand is drawn with red joints, and a red
line joins its flange to the hand.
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
# A shade darker than the real parts: the viewer's lights wash bright colours out to white.
SILVER = (160, 165, 174)
UR_BLUE = (56, 120, 196)
FLANGE = (55, 58, 66)
OUT_OF_REACH = (225, 40, 40)  # joint caps (and the gap line) when the IK cannot reach the hand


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
    """The arm's scene nodes; :meth:`show` poses them (render thread only)."""

    def __init__(self, scene: viser.SceneApi, name: str, frames_mm: np.ndarray):
        v, f = unit_cylinder()
        q, p, s, c = arm_instances(frames_mm)
        self._reached: bool | None = None
        self.node = scene.add_batched_meshes_simple(
            name, v, f, batched_wxyzs=q, batched_positions=p, batched_scales=s,
            batched_colors=c, lod="off", cast_shadow=False, receive_shadow=False)
        # From the flange to the hand it cannot reach; hidden while the pose reaches it.
        self.gap = scene.add_line_segments(
            f"{name}_gap", np.zeros((1, 2, 3), np.float32), colors=OUT_OF_REACH, thickness=3.0,
            thickness_units="screen", visible=False)
        self.label = scene.add_label(f"{name}_out_of_reach", "out of reach", visible=False,
                                     anchor="bottom-center")

    def show(self, frames_mm: np.ndarray, reached: bool = True,
             hand_mm: np.ndarray | None = None) -> None:
        """Pose the arm at ``frames_mm``, solid. ``reached`` False (an IK pose short of the hand at
        ``hand_mm``): red joint caps, a red line from the flange to the hand, "out of reach"."""
        q, p, s, c = arm_instances(frames_mm)
        if not reached:
            c[: len(HOUSINGS_MM)] = OUT_OF_REACH
        if reached != self._reached:
            self._reached = reached
            self.node.batched_colors = c
            self.gap.visible = self.label.visible = not reached
        if not reached and hand_mm is not None:
            ends = np.stack([frames_mm[6, :3, 3], np.asarray(hand_mm, float)]) * MM
            self.gap.points = ends[None].astype(np.float32)
            self.label.position = ends.mean(axis=0)
        self.node.batched_wxyzs = q
        self.node.batched_positions = p
        self.node.batched_scales = s
