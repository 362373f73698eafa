"""Disturbance events ([[disturbance]], params.DisturbanceParams): packed once, read compiled.

A run's events are packed into each member's constants (kernel.PF_EV: ``N_EVF`` floats per event,
at most params.MAX_DISTURBANCES) by :func:`pack`; the compiled functions below read them at a time
t, so the kernel (kernel.py), image mode's frame loop (frame_loop.py) and the rig's simulated arm
apply one rule each:

- :func:`camera_at`: the latest camera bump started by t (its camera pose, cumulative over the
  bumps before it, is computed here in Python once: pose_after);
- :func:`measurement_at`: whether t is in a dropout (the law is given the last measurement) and
  the image offset (px) then in force;
- :func:`hand_at`: the plant gain and the input velocity (mm/s, robot x, y, z) at t;
- :func:`window_of`: the event whose window holds t (from its start to the next event's), for the
  per-event metrics.
"""

from __future__ import annotations

import math

import numpy as np

from .camera import Camera
from .jit import njit
from .params import DISTURBANCE_KINDS, INPUT_SHAPES, MAX_DISTURBANCES, Preset
from .rotations import axis_rotation

N_EVF = 24  # floats per event
EV_KIND, EV_T0, EV_T1, EV_SHAPE = 0, 1, 2, 3  # kind code, start s, end s (inf: none), shape code
EV_AMP, EV_OMEGA, EV_FACTOR, EV_OFFSET, EV_CAM = 4, 7, 8, 9, 11  # mm/s x3, rad/s, 1, px x2, 14
N_EV = MAX_DISTURBANCES * N_EVF
INPUT, CAMERA_BUMP, PLANT_GAIN, DROPOUT, IMAGE_OFFSET = range(len(DISTURBANCE_KINDS))
STEP, RAMP, SINE = range(len(INPUT_SHAPES))
assert DISTURBANCE_KINDS[CAMERA_BUMP] == "camera_bump" and INPUT_SHAPES[SINE] == "sine"


def pose_after(camera: Camera, rotation_deg, translation_mm) -> tuple[np.ndarray, np.ndarray]:
    """(R, t) world -> camera of ``camera`` turned by rotation_deg about its own x, y, z axes
    (in that order) and moved by translation_mm in the world."""
    turn = np.eye(3)
    for axis, angle in enumerate(rotation_deg):
        turn = turn @ axis_rotation(axis, math.radians(angle))
    R = turn.T @ camera.R  # the camera's axes turned: world -> new camera
    centre = camera.centre_mm + np.asarray(translation_mm, dtype=float)
    return R, -R @ centre


def cameras(preset: Preset) -> list[tuple[float, Camera]]:
    """(start s, the camera from then on) of each camera bump, cumulative, in order."""
    cam = Camera.from_params(preset.camera)
    out = []
    for d in preset.disturbance:
        if d.kind == "camera_bump":
            R, t = pose_after(cam, d.rotation_deg, d.translation_mm)
            cam = Camera(R=R, t=t, fx=cam.fx, fy=cam.fy, width=cam.width, height=cam.height)
            out.append((d.t0_s, cam))
    return out


def camera_of(preset: Preset, t: float) -> Camera:
    """The true camera at time t (the nominal one before any bump)."""
    cam = Camera.from_params(preset.camera)
    for t0, bumped in cameras(preset):
        if t0 <= t + 1e-12:
            cam = bumped
    return cam


def pack(ev: np.ndarray, preset: Preset) -> int:
    """Write the preset's events into ev (N_EV floats); return how many there are."""
    ev[:] = 0.0
    bumps = iter(cameras(preset))
    for i, d in enumerate(preset.disturbance):
        e = ev[i * N_EVF:(i + 1) * N_EVF]
        e[EV_KIND] = DISTURBANCE_KINDS.index(d.kind)
        e[EV_T0] = d.t0_s
        e[EV_T1] = d.t1_s if d.t1_s > 0.0 else math.inf
        e[EV_SHAPE] = INPUT_SHAPES.index(d.shape)
        e[EV_AMP:EV_AMP + 3] = d.amplitude_mm_s
        e[EV_OMEGA] = 2.0 * math.pi * d.frequency_hz
        e[EV_FACTOR] = d.factor
        e[EV_OFFSET:EV_OFFSET + 2] = d.offset_px
        if d.kind == "camera_bump":
            _, cam = next(bumps)
            e[EV_CAM:EV_CAM + 9] = cam.R.ravel()
            e[EV_CAM + 9:EV_CAM + 12] = cam.t
    return len(preset.disturbance)


@njit(cache=True, inline="always")
def camera_at(ev, nev, t):
    """The index of the latest camera bump started by t, or -1 (the nominal camera)."""
    at = -1
    for i in range(nev):
        b = i * N_EVF
        if ev[b + EV_T0] > t + 1e-12:
            break
        if ev[b + EV_KIND] == CAMERA_BUMP:
            at = i
    return at


@njit(cache=True, inline="always")
def measurement_at(ev, nev, t):
    """(in a dropout at t, image offset px x, y) of the events in force at t."""
    drop, ox, oy = False, 0.0, 0.0
    for i in range(nev):
        b = i * N_EVF
        if ev[b + EV_T0] > t + 1e-12:
            break
        if t < ev[b + EV_T1] - 1e-12:
            kind = ev[b + EV_KIND]
            if kind == DROPOUT:
                drop = True
            elif kind == IMAGE_OFFSET:
                ox += ev[b + EV_OFFSET]
                oy += ev[b + EV_OFFSET + 1]
    return drop, ox, oy


@njit(cache=True, inline="always")
def hand_at(ev, nev, t):
    """(plant gain, input velocity x, y, z mm/s) of the events in force at t."""
    gain, dx, dy, dz = 1.0, 0.0, 0.0, 0.0
    for i in range(nev):
        b = i * N_EVF
        t0 = ev[b + EV_T0]
        if t0 > t + 1e-12:
            break
        kind = ev[b + EV_KIND]
        if kind == PLANT_GAIN:
            gain = ev[b + EV_FACTOR]  # the latest applies
        elif kind == INPUT and t < ev[b + EV_T1] - 1e-12:
            shape = ev[b + EV_SHAPE]
            if shape == STEP:
                k = 1.0
            elif shape == RAMP:
                k = (t - t0) / (ev[b + EV_T1] - t0)
            else:
                k = math.sin(ev[b + EV_OMEGA] * (t - t0))
            dx += k * ev[b + EV_AMP]
            dy += k * ev[b + EV_AMP + 1]
            dz += k * ev[b + EV_AMP + 2]
    return gain, dx, dy, dz


@njit(cache=True, inline="always")
def window_of(ev, nev, t):
    """The latest event started by t (its window runs to the next event's start), or -1."""
    at = -1
    for i in range(nev):
        if ev[i * N_EVF + EV_T0] > t + 1e-12:
            break
        at = i
    return at
