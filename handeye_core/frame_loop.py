"""Image mode's closed loop stepped from Python, so OpenCV can be in it: the reference loop.

The kernel (kernel.py) runs image mode itself, through raster.py's compiled render and detector.
This loop is the kernel's frame written again in Python around a :class:`Measure`, by default
imaging.py's OpenCV render and blob detector: what a real camera's loop looks like, and the
reference the kernel's image mode is checked against (tests/test_frame_loop.py). It steps the
very same member arrays (Members' rows of pf, pi, cp, wp, s, c, line, m) through the very same
compiled pieces: ``kernel.target``, ``kernel.frame_noise``, frame.py's delay line and
``control`` (the law's reset and update and the command limits), ``kernel._metrics_add`` and
``kernel.hand_step``. Only step 1 of kernel.py's frame differs: the measurement is what the
Measure finds, plus the same clipped Gaussian noise. A member is stepped here only when it is
handed a loop (``Members.loops[i] = FrameLoop(...)``); with :class:`ExactProjection` as its
measure this loop reproduces the kernel's projection trace.

Lost frames (nothing detected: behind the camera, outside the image, too small, not found): the
law is given the last measurement again (no new noise: the held value), the row's ``lost``
column is 1, and a run of more than ``camera.max_lost_frames`` consecutive lost frames stops the
run with status ``lost`` (before that frame's row). A frame with the hand behind the camera
records p as NaN and is left out of the online metrics, which are of the true image error. The
kernel's image mode applies the same rules (kernel._member).
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Protocol

import numpy as np

from . import kernel as K
from .camera import IN_FRONT_MM, Camera
from .events import camera_at, measurement_at
from .frame import control, delay_push, verdict
from .imaging import Detection, Renderer, measure
from .params import Preset

LOST = K.LOST  # status code of a run stopped on lost detection
LOST_COLUMN = K.LOST_COLUMN  # image-mode rows carry one more column: 1.0 on a lost frame
N_IMAGE_COLUMNS = K.N_IMAGE_COLUMNS


class Measure(Protocol):
    """What gives the loop its measurement of the hand at W (mm, world)."""

    def __call__(self, w_mm: np.ndarray) -> Detection: ...


class ExactProjection:
    """The kernel's measurement, as a Measure: the exact projection (never lost in front)."""

    def __init__(self, preset: Preset):
        self.cam = Camera.from_params(preset.camera)

    def set_pose(self, R: np.ndarray, t: np.ndarray) -> None:
        """The camera moved (a camera bump): project with pose (R, t mm) from now on."""
        self.cam = replace(self.cam, R=R, t=t)

    def __call__(self, w_mm: np.ndarray) -> Detection:
        c = self.cam.to_camera(w_mm)
        if not c[2] > IN_FRONT_MM:
            return Detection(False, why="behind the camera")
        return Detection(True, self.cam.fx * c[0] / c[2], self.cam.fy * c[1] / c[2])


class RenderedMeasure:
    """imaging.py's render and detect; keeps the last frame and detection (for the dashboard)."""

    def __init__(self, preset: Preset):
        self.renderer = Renderer(Camera.from_params(preset.camera), preset.marker,
                                 preset.noise.seed)
        self.image: np.ndarray | None = None
        self.detection: Detection | None = None

    def set_params(self, preset: Preset) -> None:
        cam = Camera.from_params(preset.camera)
        if (cam.width, cam.height) != (self.renderer.cam.width, self.renderer.cam.height):
            self.renderer = Renderer(cam, preset.marker, preset.noise.seed)
        self.renderer.cam = cam
        self.renderer.set_marker(preset.marker)

    def set_pose(self, R: np.ndarray, t: np.ndarray) -> None:
        """The camera moved (a camera bump): render from pose (R, t mm) from now on."""
        self.renderer.cam = replace(self.renderer.cam, R=R, t=t)

    def __call__(self, w_mm: np.ndarray) -> Detection:
        self.detection, self.image = measure(self.renderer, w_mm)
        return self.detection


class FrameLoop:
    """The image-mode stepping of one member (its arrays are handed in by Members.advance)."""

    def __init__(self, preset: Preset, measure_: Measure | None = None):
        self.measure = measure_ if measure_ is not None else RenderedMeasure(preset)
        self.max_lost = preset.camera.max_lost_frames
        self.lost_in_a_row = 0
        self.lost_frames = 0  # lost frames of the whole run
        self.last_lost = 0.0  # the lost column of the last row
        self.held: tuple[float, float] | None = None  # the last measurement
        self.why = ""  # why the run stopped as lost

    def set_params(self, preset: Preset) -> None:
        """New settings from the next frame on (the measure's camera and marker too)."""
        self.max_lost = preset.camera.max_lost_frames
        if isinstance(self.measure, RenderedMeasure):
            self.measure.set_params(preset)

    def advance(self, pf, pi, cp, wp, s, c, line, m, z, base: int, frames: int,
                rec: np.ndarray | None) -> int:
        """Advance the member by up to ``frames`` frames (kernel._member's order); write its
        rows (with the lost column) into rec when given; return the rows produced."""
        if s[K.S_STATUS] != K.RUNNING or frames <= 0:
            return 0
        law = int(pi[K.PI_LAW])
        cam = pf[K.PF_CAM:K.PF_CAM + 14]
        ev, nev, band = pf[K.PF_EV:K.PF_EV + K.N_EV], int(pi[K.PI_NEV]), float(pf[K.PF_BAND])
        bump = -2  # none yet: the true camera is set at the first frame
        fx, fy = float(cam[12]), float(cam[13])
        nsub, spf, delay = int(pi[K.PI_SUB]), int(pi[K.PI_SPF]), int(pi[K.PI_DELAY])
        ix, iy = int(pi[K.PI_IX]), int(pi[K.PI_IY])
        sigma, clip = float(pf[K.PF_SIGMA]), float(pf[K.PF_CLIP])
        fdt, h = float(pf[K.PF_FDT]), float(pf[K.PF_H])
        b, bu = float(pf[K.PF_BOUND_PX]), float(pf[K.PF_BOUND_U])
        reach, end = float(pf[K.PF_REACH]), float(pf[K.PF_DURATION]) - 1e-9
        zs = np.zeros(6)
        row = np.zeros(N_IMAGE_COLUMNS)
        rows = 0
        for j in range(frames):
            if s[K.S_STATUS] != K.RUNNING:
                break
            t = float(s[K.S_T])
            wx, wy, wz = (float(v) for v in s[K.S_W:K.S_W + 3])
            # 1. the camera (a bump moves it, the measure's too): the true projection (NaN behind
            # the camera) and the measurement
            now = camera_at(ev, nev, t)
            if now != bump:
                bump = now
                *r, tx, ty, tz = (float(v) for v in K._pose(cam, ev, bump))
                if bump >= 0 and hasattr(self.measure, "set_pose"):
                    self.measure.set_pose(np.array(r).reshape(3, 3), np.array([tx, ty, tz]))
            zc = r[6] * wx + r[7] * wy + r[8] * wz + tz
            if zc > IN_FRONT_MM:
                px = fx * (r[0] * wx + r[1] * wy + r[2] * wz + tx) / zc
                py = fy * (r[3] * wx + r[4] * wy + r[5] * wz + ty) / zc
            else:
                px = py = math.nan
            nx, ny = K.frame_noise(sigma, clip, z[base + j, 0], z[base + j, 1])
            drop, ox, oy = measurement_at(ev, nev, t) if nev else (False, 0.0, 0.0)
            det = self.measure(np.array([wx, wy, wz])) if not (drop and self.held) else None
            if det is None:  # a dropout: no new measurement, the law is given the last one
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
            row[LOST_COLUMN] = lost
            if rec is not None:
                rec[j] = row
            s[K.S_ROW:K.S_ROW + K.N_COLUMNS] = row[:K.N_COLUMNS]
            self.last_lost = lost
            rows += 1
            s[K.S_FRAME] += 1.0
            if zc > IN_FRONT_MM:
                K._metrics_add(m, pf, t, px - rx, py - ry, ux, uy)
                K._limits_add(m, px, py, ux, uy, dx, dy)
                if nev:
                    K._events_add(m, ev, nev, t, fdt, band, px - rx, py - ry)
            stop = verdict(b, bu, reach, zc > IN_FRONT_MM, px, py, mx, my, rx, ry, ux, uy, final)
            if stop != K.RUNNING:
                s[K.S_STATUS], s[K.S_EVENT_T] = stop, t
                if stop == K.DIVERGED:
                    s[K.S_REASON] = K.WHY_BOUND
                break
            # 5. the hand over the frame (the kernel's compiled motion)
            K.hand_step(pf, pi, s, ux, uy, spf)
            s[K.S_K] += 1.0
            s[K.S_T] = s[K.S_T0] + s[K.S_K] * fdt
            if s[K.S_T] >= end:
                s[K.S_STATUS] = K.FINISHED
        return rows
