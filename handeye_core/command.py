"""The loop's command limits, written once and compiled: what the hand may be sent in a frame.

A law's command (u_x, u_y) mm/s on the two driven robot axes becomes the *applied* command by two
limits, always in this order:

1. the hand-speed norm: |u| is cut to ``speed`` mm/s (robot.speed_limit_mm_s; in the rig also
   rig.speed_limit_mm_s), keeping its direction;
2. the workspace faces: a component that would carry the hand past a face of the workspace box
   within the frame is cut so the hand reaches the face and stops there; a hand already outside
   may only move back in. On a driven axis at hand position w over a frame of ``fdt`` s that is
   the clamp of u to [min(lo - w, 0) / fdt, max(hi - w, 0) / fdt].

The limits of one frame are a tuple ``lim = (speed, lo_x, hi_x, lo_y, hi_y, feed)``: speed mm/s
(inf: none), the two axes' bounds mm/s (±inf: none) and ``feed`` (1.0 or 0.0: whether the law is
fed the applied command, the anti-windup of controller.feed_applied). :func:`limit` is a pure
function of (lim, u): the kernel, the image frame loop, the rig and ``Controller`` call it once a
frame on the law's command, and every law that keeps its command in its state (the ADRC, the
LADRC and the PID) keeps :func:`fed` of it, the very same function under the feed flag, so the u
their observer or integrator reads is the one the hand gets. A command inside every limit comes
back unchanged, bit for bit; a NaN stays NaN (the divergence rule sees it).
"""

from __future__ import annotations

import math

from .jit import njit

NONE = math.inf  # "no limit" in a lim tuple
#: Bits of :func:`clip_code`: what cut a command.
CLIP_SPEED, CLIP_FACE_X, CLIP_FACE_Y = 1, 2, 4


@njit(cache=True, inline="always")
def limit(lim, ux, uy):
    """The applied command (mm/s) of the law's command (ux, uy) under the frame's limits lim."""
    speed = lim[0]
    s = math.sqrt(ux * ux + uy * uy)
    if s > speed:
        k = speed / s
        ux, uy = ux * k, uy * k
    if ux < lim[1]:
        ux = lim[1]
    elif ux > lim[2]:
        ux = lim[2]
    if uy < lim[3]:
        uy = lim[3]
    elif uy > lim[4]:
        uy = lim[4]
    return ux, uy


@njit(cache=True, inline="always")
def fed(lim, ux, uy):
    """The command (mm/s) a law's state keeps of its own command (ux, uy), the one its observer
    or integrator reads next: the applied one (:func:`limit`) when lim's feed flag is set (the
    anti-windup of controller.feed_applied), else its own."""
    if lim[5] != 0.0:
        return limit(lim, ux, uy)
    return ux, uy


@njit(cache=True, inline="always")
def clip_code(lim, ux, uy):
    """Which limits cut the command (ux, uy): CLIP_SPEED | CLIP_FACE_X | CLIP_FACE_Y bits."""
    code = 0
    s = math.sqrt(ux * ux + uy * uy)
    if s > lim[0]:
        code |= CLIP_SPEED
        k = lim[0] / s
        ux, uy = ux * k, uy * k
    if ux < lim[1] or ux > lim[2]:
        code |= CLIP_FACE_X
    if uy < lim[3] or uy > lim[4]:
        code |= CLIP_FACE_Y
    return code


@njit(cache=True, inline="always")
def face_room(lo, hi, w, fdt):
    """The bounds (mm/s) on one axis's command over a frame of fdt s, hand at w in [lo, hi] mm."""
    return min(lo - w, 0.0) / fdt, max(hi - w, 0.0) / fdt


@njit(cache=True, inline="always")
def frame_limits(speed, box, ix, iy, wx, wy, wz, fdt, feed):
    """The lim tuple of one frame: the speed norm (mm/s, inf: none), the faces of the box
    (lo x, y, z then hi x, y, z, mm; ±inf: none) on the driven robot axes ix, iy for the hand
    at (wx, wy, wz) mm, and the feed flag."""
    w0 = wx if ix == 0 else (wy if ix == 1 else wz)
    w1 = wx if iy == 0 else (wy if iy == 1 else wz)
    lox, hix = face_room(box[ix], box[3 + ix], w0, fdt)
    loy, hiy = face_room(box[iy], box[3 + iy], w1, fdt)
    return (speed, lox, hix, loy, hiy, feed)


def unlimited(feed: bool = True) -> tuple[float, float, float, float, float, float]:
    """A lim tuple without limits (the law's command is applied as it is)."""
    return (NONE, -NONE, NONE, -NONE, NONE, 1.0 if feed else 0.0)
