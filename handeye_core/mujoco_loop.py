"""The closed loop of a member with MuJoCo in it: the dynamic arm, the rendered camera, or both.

A member with ``robot.kinematics = "mujoco"`` or ``camera.measure = "mujoco"`` is stepped here,
frame by frame from Python, on the kernel's member arrays (Members' rows of pf, pi, cp, wp, s,
c, line, m) and through the kernel's compiled pieces: ``kernel.target``,
``kernel.frame_noise``, frame.py's ``delay_push``, ``control`` and ``verdict``,
``kernel._metrics_add``. Only two steps of kernel.py's frame differ:

1. the measurement: the exact projection (``camera.measure = "projection"``, as the kernel), or
   imaging.py's detector on MuJoCo's rendering of the scene (``"mujoco"``: the arm can hide the
   marker, the lights shade it), with the same clipped Gaussian noise;
5. the hand: MuJoCo's dynamic arm over the frame (mujoco_plant.MujocoArm.frame), or, for a
   kinematic arm seen by the rendered camera, the kernel's own motion (``kernel.hand_step``),
   the MuJoCo model put at its joint angles to be rendered.

Rendered frames without a detection are lost frames, as in image mode: the law is given the last
measurement, the row's lost column is 1, and more than ``camera.max_lost_frames`` in a row stop
the run as lost. A MuJoCo state that goes non-finite stops the run as diverged, reason
:data:`WHY_UNSTABLE`. Rows carry image mode's lost column (0 when nothing is rendered).
"""

from __future__ import annotations

import math

import numpy as np

from . import kernel as K
from .camera import IN_FRONT_MM
from .events import camera_at, measurement_at
from .frame import control, delay_push, verdict
from .imaging import Detection, detect
from .mujoco_plant import MujocoArm, MujocoCamera, servo_targets
from .params import Preset

LOST = K.LOST  # the status of a run stopped on lost detection (status.RunStatus.LOST)
WHY_UNSTABLE = 3  # S_REASON of a run stopped because MuJoCo's state went non-finite
UNSTABLE_REASON = ("the MuJoCo model went unstable (non-finite joint state): lower "
                   "mujoco.timestep_s or the servo bandwidth")


def uses_mujoco(preset: Preset) -> bool:
    """Whether a member of this preset is stepped by :class:`MujocoLoop`."""
    return preset.robot.kinematics == "mujoco" or preset.camera.measure == "mujoco"


#: The compiled pieces :meth:`MujocoLoop.advance` calls from Python on every path, then those of
#: a run with events (kicks, dropouts, camera bumps), of the dynamic arm and of a kinematic arm.
PIECES = (camera_at, K._pose, K.frame_noise, delay_push, K.target, K.member_limits, control,
          K._metrics_add, K._limits_add, verdict)
EVENT_PIECES = (measurement_at, K._events_add)
DYNAMIC_PIECES = (servo_targets,)
KINEMATIC_PIECES = (K.hand_step,)


def pieces(dynamic: bool, events: bool) -> tuple:
    """The compiled functions a member's loop calls: with MuJoCo's dynamic arm or not, with
    events or not."""
    return (PIECES + (EVENT_PIECES if events else ())
            + (DYNAMIC_PIECES if dynamic else KINEMATIC_PIECES))


class MujocoLoop:
    """The MuJoCo stepping of one member (its arrays are handed in by Members.advance)."""

    def __init__(self, preset: Preset, q: np.ndarray):
        self.plant = MujocoArm(preset, q)
        self.camera: MujocoCamera | None = None
        self.image: np.ndarray | None = None  # the last rendered frame (the dashboard's)
        self.detection: Detection | None = None
        self.lost_in_a_row = 0
        self.lost_frames = 0
        self.last_lost = 0.0
        self.held: tuple[float, float] | None = None
        self.why = ""
        self.dynamic = False
        self.set_params(preset, q)

    @property
    def measure(self) -> MujocoLoop:
        """What Simulation.camera_frame reads (image, detection), as image mode's measure."""
        return self

    def set_params(self, preset: Preset, q: np.ndarray) -> None:
        """New settings from the next frame on, at joint angles q rad (the member's); the model
        is rebuilt when what it is made of changed (the arm's base, the camera, the marker, the
        step), a dynamic arm keeping its joint velocities."""
        qd = self.plant.data.qvel.copy() if self.dynamic else None
        self.preset = preset
        self.dynamic = preset.robot.kinematics == "mujoco"
        self.max_lost = preset.camera.max_lost_frames
        self.plant.build(preset, q, qd if self.dynamic else None)
        if preset.camera.measure == "mujoco":
            if self.camera is None:
                self.camera = MujocoCamera(self.plant, preset)
        else:
            self.close()

    def loaded(self, pi: np.ndarray) -> bool:
        """Whether this process has every compiled piece this member's loop calls (compiled, or
        loaded from numba's cache) for its constants ``pi``; never compiles. A caller that must
        not compile (the dashboard's simulation thread) steps the loop only once they are."""
        return all(p.overloads for p in pieces(self.dynamic, int(pi[K.PI_NEV]) > 0))

    def close(self) -> None:
        """Free the renderer (if any) now."""
        if self.camera is not None:
            self.camera.close()
            self.camera = None

    def _measure(self, w: np.ndarray, proj: tuple[float, float] | None) -> Detection:
        if self.camera is None:  # the exact projection, as the kernel
            if proj is None:
                return Detection(False, why="behind the camera")
            return Detection(True, proj[0], proj[1])
        self.image = self.camera.render()
        if proj is None:
            self.detection = Detection(False, why="behind the camera")
        else:
            self.detection = detect(self.image, self.preset.marker)
        return self.detection

    def advance(self, pf, pi, cp, wp, s, c, line, m, z, base: int, frames: int,
                rec: np.ndarray | None) -> int:
        """Advance the member by up to ``frames`` frames (kernel._member's order); write its
        rows (with the lost column) into rec when given; return the rows produced."""
        if s[K.S_STATUS] != K.RUNNING or frames <= 0:
            return 0
        law = int(pi[K.PI_LAW])
        cam = pf[K.PF_CAM:K.PF_CAM + 14]
        ev, nev, band = pf[K.PF_EV:K.PF_EV + K.N_EV], int(pi[K.PI_NEV]), float(pf[K.PF_BAND])
        fx, fy = float(cam[12]), float(cam[13])
        nsub, spf, delay = int(pi[K.PI_SUB]), int(pi[K.PI_SPF]), int(pi[K.PI_DELAY])
        ix, iy = int(pi[K.PI_IX]), int(pi[K.PI_IY])
        sigma, clip = float(pf[K.PF_SIGMA]), float(pf[K.PF_CLIP])
        fdt, h = float(pf[K.PF_FDT]), float(pf[K.PF_H])
        b, bu = float(pf[K.PF_BOUND_PX]), float(pf[K.PF_BOUND_U])
        reach, end = float(pf[K.PF_REACH]), float(pf[K.PF_DURATION]) - 1e-9
        rendered = self.camera is not None
        bump = -2
        zs = np.zeros(6)
        row = np.zeros(K.N_COLUMNS + 1)
        rows = 0
        for j in range(frames):
            if s[K.S_STATUS] != K.RUNNING:
                break
            t = float(s[K.S_T])
            wx, wy, wz = (float(v) for v in s[K.S_W:K.S_W + 3])
            if not self.dynamic:  # a kinematic arm, seen by the rendered camera
                self.plant.set_q(s[K.S_Q:K.S_Q + 6])
            # 1. the camera (a bump moves it, the rendered one too) and the measurement
            now = camera_at(ev, nev, t)
            if now != bump:
                bump = now
                *r, tx, ty, tz = (float(v) for v in K._pose(cam, ev, bump))
                if self.camera is not None:
                    self.camera.set_pose(np.array(r).reshape(3, 3), np.array([tx, ty, tz]))
            zc = r[6] * wx + r[7] * wy + r[8] * wz + tz
            if zc > IN_FRONT_MM:
                px = fx * (r[0] * wx + r[1] * wy + r[2] * wz + tx) / zc
                py = fy * (r[3] * wx + r[4] * wy + r[5] * wz + ty) / zc
            elif not rendered:  # the kernel's rule: a hand behind the camera diverges
                s[K.S_STATUS], s[K.S_EVENT_T], s[K.S_REASON] = K.DIVERGED, t, K.WHY_BEHIND
                break
            else:
                px = py = math.nan
            nx, ny = K.frame_noise(sigma, clip, z[base + j, 0], z[base + j, 1])
            drop, ox, oy = measurement_at(ev, nev, t) if nev else (False, 0.0, 0.0)
            dropped = drop and s[K.S_FRAME] > 0.0
            det = None if dropped else self._measure(np.array([wx, wy, wz]),
                                                     (px, py) if zc > IN_FRONT_MM else None)
            if det is None:  # a dropout: the law is given the last measurement
                meas = self.held
            elif det.found:
                self.lost_in_a_row = 0
                meas = (det.x_px + nx + ox, det.y_px + ny + oy)
            else:
                self.lost_in_a_row += 1
                if self.held is None or self.lost_in_a_row > self.max_lost:
                    self.why = det.why
                    s[K.S_STATUS], s[K.S_EVENT_T] = LOST, t
                    break
                meas = self.held
            self.held = meas
            lost = 0.0 if det is None or det.found else 1.0
            self.lost_frames += int(lost)
            mx, my, llen, lhead = delay_push(line, int(s[K.S_LLEN]), int(s[K.S_LHEAD]), delay,
                                             meas[0], meas[1])
            s[K.S_LLEN], s[K.S_LHEAD] = llen, lhead
            # 2. the target; 3. the law and the command limits (frame.py)
            rx, ry, final = K.target(pf, pi, wp, t)
            lim = K.member_limits(pf, ix, iy, wx, wy, wz, fdt)
            ux, uy, dx, dy = control(law, c, cp, cam, lim, s[K.S_FRESH] != 0.0, mx, my, rx, ry,
                                     wx, wy, wz, ix, iy, fdt, h, nsub, zs)
            s[K.S_FRESH] = 0.0
            # 4. the row, the metrics, the stop rules
            row[:12] = (t, px, py, mx, my, rx, ry, ux, uy, wx, wy, wz)
            row[12:18] = zs
            row[K.N_COLUMNS] = lost
            if rec is not None:
                rec[j] = row
            s[K.S_ROW:K.S_ROW + K.N_COLUMNS] = row[:K.N_COLUMNS]
            self.last_lost = lost
            rows += 1
            s[K.S_FRAME] += 1.0
            seen = zc > IN_FRONT_MM
            if seen:
                K._metrics_add(m, pf, t, px - rx, py - ry, ux, uy)
                K._limits_add(m, px, py, ux, uy, dx, dy)
                if nev:
                    K._events_add(m, ev, nev, t, fdt, band, px - rx, py - ry)
            stop = verdict(b, bu, reach, seen, px, py, mx, my, rx, ry, ux, uy, final)
            if stop != K.RUNNING:
                s[K.S_STATUS], s[K.S_EVENT_T] = stop, t
                if stop == K.DIVERGED:
                    s[K.S_REASON] = K.WHY_BOUND
                break
            # 5. the hand over the frame
            if self.dynamic:
                self.plant.v[:3] = s[K.S_V:K.S_V + 3]
                ok = self.plant.frame(pf, pi, ux, uy, t, fdt)
                s[K.S_V:K.S_V + 3] = self.plant.v[:3]
                if not ok:
                    s[K.S_STATUS], s[K.S_EVENT_T], s[K.S_REASON] = K.DIVERGED, t, WHY_UNSTABLE
                    break
                s[K.S_Q:K.S_Q + 6] = self.plant.data.qpos
                s[K.S_W:K.S_W + 3] = self.plant.hand_mm()
            else:
                K.hand_step(pf, pi, s, ux, uy, spf)
            s[K.S_K] += 1.0
            s[K.S_T] = s[K.S_T0] + s[K.S_K] * fdt
            if s[K.S_T] >= end:
                s[K.S_STATUS] = K.FINISHED
        return rows
