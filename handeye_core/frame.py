"""What a camera frame does after its measurement, written once and compiled.

Every loop that closes through a measurement calls these: the kernel's frame (kernel.py), image
mode's frame loop (frame_loop.py), the rig's loop (app/rig/loop.py) and ``Controller.step``
(controller.py). They differ only in where the measurement comes from and what moves the hand.

- :func:`delay_push`: the measurement into the delay line, out the one ``delay`` frames old;
- :func:`verdict`: the stop rules of the frame's row (a bound crossed: diverged; the last
  target reached: reached);
- :func:`control`: the law's step of the frame: its fresh-start reset (at the first frame, after
  a change of law or an Arm), its update, and the command limits of command.py (the speed norm,
  the workspace faces), returning the applied command beside the law's own. The law is fed the
  applied one (controller.feed_applied, the anti-windup) through the same lim tuple
  (command.frame_limits makes it for the hand's position).
"""

from __future__ import annotations

import math

from .command import limit
from .controllers import law_reset, law_update
from .jit import njit
from .status import RunStatus

LINE = 101  # delay line capacity: camera.delay_frames <= 100, plus the newest frame
# a run's status (kernel.py's S_STATUS) as the ints numba compiles, from the one enum
RUNNING, FINISHED, REACHED, DIVERGED, LOST = (int(s) for s in (
    RunStatus.RUNNING, RunStatus.FINISHED, RunStatus.REACHED, RunStatus.DIVERGED, RunStatus.LOST))


@njit(cache=True, inline="always")
def delay_push(line, llen, lhead, delay, mx, my):
    """Push this frame's measurement (px) into the delay line (LINE rows of (x, y), llen held
    from lhead on); return the measurement ``delay`` frames old (the oldest held until the line
    is full) and the line's new (llen, lhead). delay = 0 gives the measurement back."""
    if not delay:
        return mx, my, llen, lhead
    slot = (lhead + llen) % LINE
    line[slot, 0], line[slot, 1] = mx, my
    llen += 1
    if llen > delay + 1:
        lhead = (lhead + 1) % LINE
        llen -= 1
    return line[lhead, 0], line[lhead, 1], llen, lhead


@njit(cache=True, inline="always")
def control(law, c, cp, cam, lim, fresh, mx, my, rx, ry, wx, wy, wz, ix, iy, fdt, h, nsub, zs):
    """One frame of the law: (ux, uy) applied and (dx, dy) its own command, mm/s.

    fresh: start the law at rest on the measurement mx, my (px) first. lim: the frame's limits
    (command.py); the law reads its feed flag, and the applied command is command.limit of the
    law's own, the very function the law's substeps were fed through."""
    if fresh:
        law_reset(law, c, cp, mx, my, rx, ry, wx, wy, wz, ix, iy)
    dx, dy = law_update(law, c, cp, cam, rx, ry, mx, my, wx, wy, wz, ix, iy, fdt, h, nsub, zs,
                        lim)
    ux, uy = limit(lim, dx, dy)
    return ux, uy, dx, dy


@njit(cache=True, inline="always")
def verdict(b, bu, reach, seen, px, py, mx, my, rx, ry, ux, uy, final):
    """The stop rule of one row: DIVERGED when a value leaves its bound (|p|, |p - p*| and the
    measurement |pm| within b px, the command |u| within bu mm/s; p only when the hand was
    ``seen`` in front of the camera), REACHED when a step task's last target (``final``) is
    reached (|pm - p*| < reach px, reach > 0), else RUNNING. NaN is out of every bound."""
    p_bad = seen and not (-b < px < b and -b < py < b and -b < px - rx < b and -b < py - ry < b)
    if p_bad or not (-bu < ux < bu and -bu < uy < bu and -b < mx < b and -b < my < b):
        return DIVERGED
    if reach > 0.0 and final and math.hypot(mx - rx, my - ry) < reach:
        return REACHED
    return RUNNING
