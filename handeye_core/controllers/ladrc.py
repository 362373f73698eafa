"""Linear ADRC (Gao's bandwidth parameterisation), one per image axis.

Per axis the plant is dp/dt = b0 u + f with f the total disturbance. ESO with observer bandwidth
ω_o, substeps of h = frame period / substeps like the ADRC, stepped by controller.ladrc.
discretisation:
- "euler" (the default): explicit Euler of the continuous ESO (gains l1 = 2 ω_o, l2 = ω_o²):
  1. e = z1 - y;  dz1 = z2 + b0 u - l1 e;  dz2 = -l2 e   (from the state and the previous u)
  2. z1 += h dz1;  z2 += h dz2
- "zoh": the exact discrete observer of the integrator chain under a zero-order hold, in the
  predict-correct ("current observer") form of pyadrc's StateSpace (Herbst, arXiv:1908.04610),
  gains k1 = 1 - β², k2 = (1 - β)² / h with β = exp(-ω_o h) (a double observer pole at β):
  1. q1 = z1 + h (z2 + b0 u);  q2 = z2   (the prediction from the previous u)
  2. e = y - q1;  z1 = q1 + k1 e;  z2 = q2 + k2 e
then, either way,
  3. u = (ω_c (p* - z1) [+ v*] - z2) / b0     (v*: the feed-forward of ibvs.py)
k1 and k2 depend only on ω_o and h, so pack() computes them once. It starts at rest on the first
measurement: z1 = y, z2 = 0, u = 0. With controller.feed_applied (the default) the u the ESO
reads is the applied command (command.py's limits; adrc.py says why).

Trace columns: z1 = the reference p* (LADRC has no tracking differentiator), z2 = the ESO estimate
of the position (px), z3 = the ESO estimate of the total disturbance (px/s), per axis.
"""

from __future__ import annotations

import math

from ..command import limit
from ..jit import njit
from ..laws import facts
from ..params import LadrcAxisGains, LadrcParams, Preset
from .ibvs import feedforward

FACTS = facts("ladrc")
STATE = ("z1_x", "z2_x", "u_x", "ref_x", "z1_y", "z2_y", "u_y", "ref_y",
         "ff_rx", "ff_ry", "ff_vx", "ff_vy")
TRACE = ("p*_x", "z1_x", "z2_x", "p*_y", "z1_y", "z2_y")


AXIS = 6  # packed floats per axis: l1, l2, ω_c, b0 (euler and zoh), k1, k2 (zoh)


def zoh_gains(omega_o: float, h: float) -> tuple[float, float]:
    """The zoh observer's gains (k1 [1], k2 [1/s]) for bandwidth ω_o rad/s and substep h s:
    1 - β² and (1 - β)² / h with β = exp(-ω_o h), written with expm1 so that they keep their
    relative precision at small ω_o h."""
    m = math.expm1(-omega_o * h)  # β - 1
    return -m * (2.0 + m), m * m / h


def axis_pack(g: LadrcAxisGains, h: float) -> list[float]:
    """One axis's AXIS packed floats for substep h s."""
    return [2.0 * g.omega_o, g.omega_o**2, g.omega_c, g.b0, *zoh_gains(g.omega_o, h)]


def pack(p: Preset) -> list[float]:
    c = p.controller.ladrc
    h = p.frame_dt_s / p.controller.substeps  # the kernel's substep (members.py PF_H)
    out = [float(c.feedforward), 1.0 if c.discretisation == "zoh" else 0.0]
    for g in (c.x, c.y):
        out += axis_pack(g, h)
    return out


@njit(cache=True, inline="always")
def axis_substep(p, j, z1, z2, u, ref, y, h, ff, zoh):
    """One substep of the axis with gains p[j:j+AXIS], ESO state (z1, z2) and the u it was fed,
    by explicit Euler or (zoh) by the exact observer; returns the new (z1, z2, u)."""
    l1, l2, wc, b0 = p[j], p[j + 1], p[j + 2], p[j + 3]
    if zoh:
        k1, k2 = p[j + 4], p[j + 5]
        q1 = z1 + h * (z2 + b0 * u)
        e = y - q1
        z1, z2 = q1 + k1 * e, z2 + k2 * e
    else:
        e = z1 - y
        z1, z2 = z1 + h * (z2 + b0 * u - l1 * e), z2 - h * l2 * e
    return z1, z2, (wc * (ref - z1) + ff - z2) / b0


@njit(cache=True, inline="always")
def axis_update(c, i, p, j, ref, y, h, substeps, ff, zoh):
    z1, z2, u = c[i], c[i + 1], c[i + 2]
    for _ in range(substeps):
        z1, z2, u = axis_substep(p, j, z1, z2, u, ref, y, h, ff, zoh)
    c[i], c[i + 1], c[i + 2], c[i + 3] = z1, z2, u, ref
    return u


@njit(cache=True)
def reset(c, p, mx, my, rx, ry, wx, wy, wz, ix, iy):
    c[8], c[9], c[10], c[11] = rx, ry, 0.0, 0.0
    c[0], c[1], c[2] = mx, 0.0, 0.0
    c[4], c[5], c[6] = my, 0.0, 0.0


@njit(cache=True)
def update(c, p, cam, rx, ry, mx, my, wx, wy, wz, ix, iy, fdt, h, n, z, lim):
    """Both axes by n substeps; returns the law's command (ux, uy) mm/s of the last substep.
    With lim's feed flag set each substep's u goes through command.limit before the next
    substep's ESO reads it (the anti-windup, as in adrc.py)."""
    vx, vy = feedforward(c, 8, p[0] != 0.0, rx, ry, fdt)
    x1, x2, ux = c[0], c[1], c[2]
    y1, y2, uy = c[4], c[5], c[6]
    dx, dy = ux, uy
    feed = lim[5] != 0.0
    zoh = p[1] != 0.0
    for _ in range(n):
        x1, x2, dx = axis_substep(p, 2, x1, x2, ux, rx, mx, h, vx, zoh)
        y1, y2, dy = axis_substep(p, 2 + AXIS, y1, y2, uy, ry, my, h, vy, zoh)
        if feed:
            ux, uy = limit(lim, dx, dy)
        else:
            ux, uy = dx, dy
    c[0], c[1], c[2], c[3] = x1, x2, ux, rx
    c[4], c[5], c[6], c[7] = y1, y2, uy, ry
    z[0], z[1], z[2], z[3], z[4], z[5] = c[3], c[0], c[1], c[7], c[4], c[5]
    return dx, dy


def _law():
    from . import Law, c_ladrc

    return Law.from_facts(FACTS, LadrcParams, pack, STATE, TRACE, reset, update,
                        c=c_ladrc)


LAW = _law()


class Axis:
    """One axis's LADRC stepped on its own (tests, tools): the kernel's compiled axis_update.
    zoh_h: the substep (s) of the exact observer; None = explicit Euler."""

    def __init__(self, gains: LadrcAxisGains, zoh_h: float | None = None):
        import numpy as np

        self._c = np.zeros(4)
        self._p = np.array(axis_pack(gains, zoh_h if zoh_h is not None else 1.0))
        self._zoh = zoh_h is not None

    def reset(self, y: float) -> None:
        """Start at rest on the measurement y."""
        self._c[:3] = (y, 0.0, 0.0)

    def update(self, ref: float, y: float, h: float, substeps: int = 1, ff: float = 0.0) -> float:
        return axis_update(self._c, 0, self._p, 0, float(ref), float(y), float(h), int(substeps),
                           float(ff), self._zoh)

    z1 = property(lambda self: float(self._c[0]))
    z2 = property(lambda self: float(self._c[1]))
    u = property(lambda self: float(self._c[2]))
