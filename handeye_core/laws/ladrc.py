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

The C template ``C`` mirrors the compiled source line by line (and ibvs.feedforward), in the same
order of floating-point operations (adrc.py says why).
"""

from __future__ import annotations

import math
from typing import Literal

from pydantic import Field, field_validator

from ..lawkit import CTemplate, LawFacts, Slot, axis_slots, compiled_name, kernel
from ..section import GAIN_MAX, JACOBIAN_MAX, Section, nonzero, param
from .ibvs import feedforward


class LadrcAxisGains(Section):
    """Linear ADRC of one image axis, Gao's bandwidth parameterisation (see laws/ladrc.py)."""

    omega_o: float = param(40.0, "observer bandwidth ω_o (gains 2 ω_o, ω_o²)", "rad/s", gt=0,
                           le=GAIN_MAX, ui=(0.1, 2000.0, 0.1), log=True)
    omega_c: float = param(10.0, "controller bandwidth ω_c", "rad/s", gt=0, le=GAIN_MAX,
                           ui=(0.1, 500.0, 0.1), log=True)
    b0: float = param(0.5, "input gain estimate b0 (the diagonal Jacobian entry)", "px/mm",
                      ge=-JACOBIAN_MAX, le=JACOBIAN_MAX, ui=(-3.0, 3.0, 0.01))

    _b0_not_zero = field_validator("b0")(nonzero("u = (...) / b0"))


class LadrcParams(Section):
    """Linear ADRC (kind = "ladrc"): a 2-state ESO and a P law per image axis."""

    discretisation: Literal["euler", "zoh"] = param(
        "euler", "how the ESO is stepped each substep h: euler = explicit Euler from the previous "
        "u (unstable from omega_o h of about 0.8); zoh = the exact zero-order-hold observer of "
        "pyadrc's StateSpace (double pole at exp(-omega_o h), stable at any omega_o h)")
    feedforward: bool = param(False, "add dp*/dt, estimated by a finite difference of the "
                              "target samples, to the control law")
    x: LadrcAxisGains = Field(default_factory=LadrcAxisGains, description="LADRC of image axis x")
    y: LadrcAxisGains = Field(default_factory=LadrcAxisGains, description="LADRC of image axis y")


MODEL = LadrcParams
FACTS = LawFacts("ladrc", 3, "controller.ladrc", "ladrc (linear ADRC)",
                 title="linear ADRC baseline", image_only=True, jacobian=("x.b0", "y.b0"),
                 observer_gain=("x.b0", "y.b0"))
STATE = ("z1_x", "z2_x", "u_x", "ref_x", "z1_y", "z2_y", "u_y", "ref_y",
         "ff_rx", "ff_ry", "ff_vx", "ff_vy")
TRACE = ("p*_x", "z1_x", "z2_x", "p*_y", "z1_y", "z2_y")


AXIS = 6  # packed floats per axis: l1, l2, ω_c, b0 (euler and zoh), k1, k2 (zoh)

fed = compiled_name("command", "fed")


def stepping(preset) -> str:
    """How its observer is stepped, in words (the C export's banner)."""
    exact = preset.controller.ladrc.discretisation == "zoh"
    return "exact (zero-order-hold)" if exact else "Euler"


def zoh_gains(omega_o: float, h: float) -> tuple[float, float]:
    """The zoh observer's gains (k1 [1], k2 [1/s]) for bandwidth ω_o rad/s and substep h s:
    1 - β² and (1 - β)² / h with β = exp(-ω_o h), written with expm1 so that they keep their
    relative precision at small ω_o h."""
    m = math.expm1(-omega_o * h)  # β - 1
    return -m * (2.0 + m), m * m / h


def axis_pack(g: LadrcAxisGains, h: float) -> list[float]:
    """One axis's AXIS packed floats for substep h s."""
    return [2.0 * g.omega_o, g.omega_o**2, g.omega_c, g.b0, *zoh_gains(g.omega_o, h)]


def pack(p) -> list[float]:
    """feedforward, zoh, then the AXIS floats of axis x and of axis y (axis_pack)."""
    c = p.controller.ladrc
    h = p.frame_dt_s / p.controller.substeps  # the kernel's substep (members.py PF_H)
    out = [float(c.feedforward), 1.0 if c.discretisation == "zoh" else 0.0]
    for g in (c.x, c.y):
        out += axis_pack(g, h)
    return out


@kernel(inline=True)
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


@kernel(inline=True)
def axis_update(c, i, p, j, ref, y, h, substeps, ff, zoh):
    z1, z2, u = c[i], c[i + 1], c[i + 2]
    for _ in range(substeps):
        z1, z2, u = axis_substep(p, j, z1, z2, u, ref, y, h, ff, zoh)
    c[i], c[i + 1], c[i + 2], c[i + 3] = z1, z2, u, ref
    return u


@kernel
def reset(c, p, mx, my, rx, ry, wx, wy, wz, ix, iy):
    c[8], c[9], c[10], c[11] = rx, ry, 0.0, 0.0
    c[0], c[1], c[2] = mx, 0.0, 0.0
    c[4], c[5], c[6] = my, 0.0, 0.0


@kernel
def update(c, p, cam, rx, ry, mx, my, wx, wy, wz, ix, iy, fdt, h, n, z, lim):
    """Both axes by n substeps; returns the law's command (ux, uy) mm/s of the last substep.
    The u slots keep command.fed of each substep's u, which the next substep's ESO reads (the
    anti-windup, as in adrc.py)."""
    vx, vy = feedforward(c, 8, p[0] != 0.0, rx, ry, fdt)
    x1, x2, ux = c[0], c[1], c[2]
    y1, y2, uy = c[4], c[5], c[6]
    dx, dy = ux, uy
    zoh = p[1] != 0.0
    for _ in range(n):
        x1, x2, dx = axis_substep(p, 2, x1, x2, ux, rx, mx, h, vx, zoh)
        y1, y2, dy = axis_substep(p, 2 + AXIS, y1, y2, uy, ry, my, h, vy, zoh)
        ux, uy = fed(lim, dx, dy)
    c[0], c[1], c[2], c[3] = x1, x2, ux, rx
    c[4], c[5], c[6], c[7] = y1, y2, uy, ry
    z[0], z[1], z[2], z[3], z[4], z[5] = c[3], c[0], c[1], c[7], c[4], c[5]
    return dx, dy


class Axis:
    """One axis's LADRC stepped on its own (tests, tools): the kernel's axis_update, compiled once
    handeye_core.controllers is imported (before, the same source interpreted).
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


_AXIS_SLOTS = (
    Slot("l1", "2 omega_o, the Euler ESO's gain on the output error", ("omega_o",)),
    Slot("l2", "omega_o^2, the Euler ESO's disturbance gain", ("omega_o",)),
    Slot("omega_c"), Slot("b0"),
    Slot("k1", "1 - exp(-2 omega_o H), the zoh ESO's gain on the output error", ("omega_o",)),
    Slot("k2", "(1 - exp(-omega_o H))^2 / H, the zoh ESO's disturbance gain", ("omega_o",)),
)
_SLOTS = (Slot("feedforward"),
          Slot("zoh", '1 if discretisation = "zoh" (the exact observer), 0 if "euler"',
               ("discretisation",)),
          *axis_slots("x", _AXIS_SLOTS), *axis_slots("y", _AXIS_SLOTS))

C = CTemplate(SLOTS=_SLOTS, LAW=r"""
/* ibvs.feedforward: v* from the target samples (c[i..i+3] = last rx, ry, vx, vy) */
static void feedforward(double *c, int i, int enabled, double rx, double ry, double fdt,
                        double *vx, double *vy)
{
    if (enabled) {
        c[i + 2] = (rx - c[i]) / fdt;
        c[i + 3] = (ry - c[i + 1]) / fdt;
    } else { /* also after a live switch-off */
        c[i + 2] = c[i + 3] = 0.0;
    }
    c[i] = rx;
    c[i + 1] = ry;
    *vx = c[i + 2];
    *vy = c[i + 3];
}

/* ladrc.axis_substep: one substep of the axis with gains p[j..j+5], ESO state z[0..1] and the u
 * it was fed, by explicit Euler or (zoh) by the exact observer; returns the new u */
static double axis_substep(const double *p, int j, double *z, double u, double ref, double y,
                           double h, double ff, int zoh)
{
    const double l1 = p[j], l2 = p[j + 1], wc = p[j + 2], b0 = p[j + 3];
    double z1 = z[0], z2 = z[1];
    double e, n1, n2, q1;
    if (zoh) {
        const double k1 = p[j + 4], k2 = p[j + 5];
        q1 = z1 + h * (z2 + b0 * u);
        e = y - q1;
        n1 = q1 + k1 * e;
        n2 = z2 + k2 * e;
    } else {
        e = z1 - y;
        n1 = z1 + h * (z2 + b0 * u - l1 * e);
        n2 = z2 - h * l2 * e;
    }
    z[0] = n1;
    z[1] = n2;
    return (wc * (ref - n1) + ff - n2) / b0;
}

/* ladrc.reset: at rest on the measurement (z1 = pm, z2 = 0, u = 0), feed-forward on the target */
static void reset(double *c, const double *p, double mx, double my, double rx, double ry)
{
    (void)p;
    c[8] = rx;
    c[9] = ry;
    c[10] = 0.0;
    c[11] = 0.0;
    c[0] = mx;
    c[1] = 0.0;
    c[2] = 0.0;
    c[4] = my;
    c[5] = 0.0;
    c[6] = 0.0;
}

/* ladrc.update: the feed-forward, then both axes by n substeps; the law's command (dx, dy) mm/s
 * of the last substep (the anti-windup through lim as in adrc.update) */
static void update(double *c, const double *p, double rx, double ry, double mx, double my,
                   double fdt, double h, int n, const double *lim, double *dx, double *dy)
{
    double vx, vy, ux = c[2], uy = c[6];
    int k, zoh = p[1] != 0.0;
    feedforward(c, 8, p[0] != 0.0, rx, ry, fdt, &vx, &vy);
    *dx = ux;
    *dy = uy;
    for (k = 0; k < n; k++) {
        *dx = axis_substep(p, 2, &c[0], ux, rx, mx, h, vx, zoh);
        *dy = axis_substep(p, 8, &c[4], uy, ry, my, h, vy, zoh);
        fed(lim, *dx, *dy, &ux, &uy);
    }
    c[2] = ux;
    c[3] = rx;
    c[6] = uy;
    c[7] = ry;
}
""")
