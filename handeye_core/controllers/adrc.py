"""The per-axis ADRC of the paper: fal (eq. 13) and the controller of eq. 12, on both image axes.

Discretisation (explicit Euler, step h = frame period / substeps, measurement and target held).
One substep, in this order:

1. derivatives from the current state and the previous output u:
   dz1 = -r fal(z1 - p*, α0, δ0);  ε0 = z2 - y;
   dz2 = z3 - b1 fal(ε0, α1, δ1) + Ĵ u;  dz3 = -b2 fal(ε0, α2, δ2)
2. z += h dz (all three at once);
3. NLSEF from the updated state: ε1 = z1 - z2;  u0 = k0 fal(ε1, α, δ);  u = u0 - z3 / Ĵ.

The u of the last substep is the command held until the next frame. It starts at rest on the
first measurement: z1 = z2 = y, z3 = 0, u = 0.

Anti-windup (controller.feed_applied, on by default): the u that step 1 feeds the ESO is the
*applied* command, each substep's u passed through the loop's command limits (command.py: the
speed norm, the workspace faces). A clipped command is then not mistaken for a disturbance that
z3 must make up for. Where no limit acts the applied u is the law's own, bit for bit.
"""

from __future__ import annotations

from ..command import limit
from ..jit import njit
from ..laws import facts
from ..params import AxisGains, Preset

FACTS = facts("adrc")
STATE = ("z1_x", "z2_x", "z3_x", "u_x", "z1_y", "z2_y", "z3_y", "u_y")
TRACE = ("z1_x", "z2_x", "z3_x", "z1_y", "z2_y", "z3_y")
_AXIS = 17  # packed floats per axis


def pack_axis(g: AxisGains) -> list[float]:
    """One axis's gains with the linear-zone slopes δ^(α-1) precomputed (they only change with
    the gains)."""
    return [g.r, g.alpha0, g.delta0, g.delta0 ** (g.alpha0 - 1.0),
            g.b1, g.alpha1, g.delta1, g.delta1 ** (g.alpha1 - 1.0),
            g.b2, g.alpha2, g.delta2, g.delta2 ** (g.alpha2 - 1.0),
            g.k0, g.alpha, g.delta, g.delta ** (g.alpha - 1.0), g.j_hat]


def pack(p: Preset) -> list[float]:
    return pack_axis(p.controller.x) + pack_axis(p.controller.y)


@njit(cache=True)
def fal(e: float, alpha: float, delta: float) -> float:
    """Han's fal (eq. 13): |e|^α sign(e) outside ±δ, the line e / δ^(1-α) inside (δ > 0)."""
    if e > delta:
        return e**alpha
    if e < -delta:
        return -((-e) ** alpha)
    return e / delta ** (1.0 - alpha)


@njit(cache=True, inline="always")
def axis_substep(p, j, z1, z2, z3, u, ref, y, h):
    """One Euler substep of the axis with gains p[j:j+17], state (z1, z2, z3) and the u its ESO
    was fed; returns the new (z1, z2, z3, u)."""
    r, a0, d0, s0 = p[j], p[j + 1], p[j + 2], p[j + 3]
    b1, a1, d1, s1 = p[j + 4], p[j + 5], p[j + 6], p[j + 7]
    b2, a2, d2, s2 = p[j + 8], p[j + 9], p[j + 10], p[j + 11]
    k0, a, d, s, jh = p[j + 12], p[j + 13], p[j + 14], p[j + 15], p[j + 16]
    # fal inlined, in the order of eq. 12 (the golden traces pin the rounding).
    e = z1 - ref
    f0 = e**a0 if e > d0 else (-((-e) ** a0) if e < -d0 else e * s0)
    e = z2 - y
    f1 = e**a1 if e > d1 else (-((-e) ** a1) if e < -d1 else e * s1)
    f2 = e**a2 if e > d2 else (-((-e) ** a2) if e < -d2 else e * s2)
    z1, z2, z3 = z1 - h * r * f0, z2 + h * (z3 - b1 * f1 + jh * u), z3 - h * b2 * f2
    e = z1 - z2
    f = e**a if e > d else (-((-e) ** a) if e < -d else e * s)
    return z1, z2, z3, k0 * f - z3 / jh


@njit(cache=True, inline="always")
def axis_update(c, i, p, j, ref, y, h, substeps):
    """Advance the axis whose state is c[i:i+4] (gains p[j:j+17]) by ``substeps``; return u."""
    z1, z2, z3, u = c[i], c[i + 1], c[i + 2], c[i + 3]
    for _ in range(substeps):
        z1, z2, z3, u = axis_substep(p, j, z1, z2, z3, u, ref, y, h)
    c[i], c[i + 1], c[i + 2], c[i + 3] = z1, z2, z3, u
    return u


@njit(cache=True)
def reset(c, p, mx, my, rx, ry, wx, wy, wz, ix, iy):
    c[0] = c[1] = mx
    c[2] = c[3] = 0.0
    c[4] = c[5] = my
    c[6] = c[7] = 0.0


@njit(cache=True)
def update(c, p, cam, rx, ry, mx, my, wx, wy, wz, ix, iy, fdt, h, n, z, lim):
    """Both axes by n substeps; returns the law's command (ux, uy) mm/s of the last substep.

    With lim's feed flag set, each substep's command is passed through command.limit before the
    next substep's ESO reads it (the anti-windup), so the u slots hold the applied command; the
    axes advance side by side, as the limit couples them. Without it the slots hold the law's
    own u, the paper's loop."""
    x1, x2, x3, ux = c[0], c[1], c[2], c[3]
    y1, y2, y3, uy = c[4], c[5], c[6], c[7]
    dx, dy = ux, uy
    feed = lim[5] != 0.0
    for _ in range(n):
        x1, x2, x3, dx = axis_substep(p, 0, x1, x2, x3, ux, rx, mx, h)
        y1, y2, y3, dy = axis_substep(p, _AXIS, y1, y2, y3, uy, ry, my, h)
        if feed:
            ux, uy = limit(lim, dx, dy)
        else:
            ux, uy = dx, dy
    c[0], c[1], c[2], c[3] = x1, x2, x3, ux
    c[4], c[5], c[6], c[7] = y1, y2, y3, uy
    z[0], z[1], z[2], z[3], z[4], z[5] = x1, x2, x3, y1, y2, y3
    return dx, dy


def _law():
    from . import Law, c_adrc

    return Law.from_facts(FACTS, AxisGains, pack, STATE, TRACE, reset, update,
                        c=c_adrc)


LAW = _law()


class Axis:
    """One axis's ADRC stepped on its own (tests, tools): the kernel's compiled axis_update."""

    def __init__(self, gains: AxisGains):
        import numpy as np

        self._c = np.zeros(4)
        self.set_gains(gains)

    def set_gains(self, gains: AxisGains) -> None:
        """Use new gains from the next update on; the state carries over."""
        import numpy as np

        self.gains = gains
        self._p = np.array(pack_axis(gains))

    def reset(self, y: float) -> None:
        """Start at rest on the measurement y: z1 = z2 = y, z3 = 0, u = 0."""
        self._c[:] = (y, y, 0.0, 0.0)

    def update(self, ref: float, y: float, h: float, substeps: int = 1) -> float:
        """Advance by ``substeps`` Euler steps of h seconds; return u, mm/s."""
        return axis_update(self._c, 0, self._p, 0, float(ref), float(y), float(h), int(substeps))

    z1 = property(lambda self: float(self._c[0]))
    z2 = property(lambda self: float(self._c[1]))
    z3 = property(lambda self: float(self._c[2]))
    u = property(lambda self: float(self._c[3]))
