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

Its gains are the tables controller.x and controller.y (one :class:`AxisGains` each, the
law with axis gains), not a table of its kind. The C template ``C`` mirrors ``axis_substep``,
``reset`` and ``update`` statement by statement and in the same order of floating-point operations
(C's left-to-right evaluation of ``h * r * f0`` and ``z3 - b1 * f1 + jh * u`` is Python's), so that
compiled without contraction (-ffp-contract=off) it gives the kernel's numbers. ``**`` is numba's
llvm.pow, a call of libm's pow; there it is pow. The kernel's arguments that this law never reads
(camera, hand, axis map, trace columns) are left out of it.
"""

from __future__ import annotations

from pydantic import field_validator

from ..lawkit import CTemplate, LawFacts, Slot, axis_slots, compiled_name, kernel
from ..section import DELTA_MIN, GAIN_MAX, JACOBIAN_MAX, Section, nonzero, param


class AxisGains(Section):
    """The 13 gains of one per-axis ADRC (paper eq. 12-13). Defaults: reading T1 of Table 1."""

    r: float = param(30.0, "TD speed factor: how fast z1 follows the target", "px^(1-α0)/s",
                     gt=0, le=GAIN_MAX, ui=(0.1, 1000.0, 0.1), log=True)
    alpha0: float = param(0.5, "TD fal exponent", "1", gt=0, le=1, ui=(0.01, 1.0, 0.01))
    delta0: float = param(0.1, "TD fal linear zone half-width", "px", gt=0, le=GAIN_MAX,
                          ui=(0.001, 100.0, 0.001), log=True)
    b1: float = param(10.0, "ESO gain on the output error (z2 correction)", "px^(1-α1)/s",
                      gt=0, le=GAIN_MAX, ui=(0.1, 2000.0, 0.1), log=True)
    alpha1: float = param(0.1, "ESO z2 fal exponent", "1", gt=0, le=1, ui=(0.01, 1.0, 0.01))
    delta1: float = param(0.1, "ESO z2 fal linear zone half-width", "px", gt=0, le=GAIN_MAX,
                          ui=(0.001, 100.0, 0.001), log=True)
    b2: float = param(10.0, "ESO gain of the disturbance estimate z3", "px^(1-α2)/s^2",
                      gt=0, le=GAIN_MAX, ui=(0.1, 5000.0, 0.1), log=True)
    alpha2: float = param(0.1, "ESO z3 fal exponent", "1", gt=0, le=1, ui=(0.01, 1.0, 0.01))
    delta2: float = param(0.1, "ESO z3 fal linear zone half-width", "px", gt=0, le=GAIN_MAX,
                          ui=(0.001, 100.0, 0.001), log=True)
    k0: float = param(60.0, "NLSEF gain: velocity commanded per unit of fal(z1 - z2)",
                      "mm/s per px^α", gt=0, le=GAIN_MAX, ui=(0.1, 2000.0, 0.1), log=True)
    alpha: float = param(0.9, "NLSEF fal exponent", "1", gt=0, le=1, ui=(0.01, 1.0, 0.01))
    delta: float = param(10.0, "NLSEF fal linear zone half-width", "px", gt=0, le=GAIN_MAX,
                         ui=(0.001, 100.0, 0.001), log=True)
    j_hat: float = param(0.9, "estimate of the diagonal image Jacobian entry (J11 or J22)", "px/mm",
                         ge=-JACOBIAN_MAX, le=JACOBIAN_MAX, ui=(-3.0, 3.0, 0.01))

    _j_hat_not_zero = field_validator("j_hat")(nonzero("u = u0 - z3 / j_hat"))

    @field_validator("delta0", "delta1", "delta2", "delta")
    @classmethod
    def _zone_not_vanishing(cls, value: float) -> float:
        if value < DELTA_MIN:  # after gt=0: a positive zone so narrow its slope overflows
            raise ValueError(f"must be >= {DELTA_MIN:g} (got {value:g}): fal's linear-zone slope "
                             f"delta^(alpha - 1) reaches 1/delta, which must stay finite")
        return value


GAIN_NAMES: tuple[str, ...] = tuple(AxisGains.model_fields)
MODEL = AxisGains

#: tune varies all 13 gains when none are given, the same on both axes ("Same ADRCs with same
#: control parameters are used in both the x and y directions").
FACTS = LawFacts("adrc", 0, "controller", "adrc (eq. 12)", title="ADRC", axis_gains=True,
                 requires_gains=True, image_only=True,
                 tune=tuple(f"controller.*.{name}" for name in GAIN_NAMES),
                 jacobian=("x.j_hat", "y.j_hat"), observer_gain=("x.j_hat", "y.j_hat"))
STATE = ("z1_x", "z2_x", "z3_x", "u_x", "z1_y", "z2_y", "z3_y", "u_y")
TRACE = ("z1_x", "z2_x", "z3_x", "z1_y", "z2_y", "z3_y")
_AXIS = 17  # packed floats per axis

fed = compiled_name("command", "fed")


def pack_axis(g: AxisGains) -> list[float]:
    """One axis's gains with the linear-zone slopes δ^(α-1) precomputed (they only change with
    the gains)."""
    return [g.r, g.alpha0, g.delta0, g.delta0 ** (g.alpha0 - 1.0),
            g.b1, g.alpha1, g.delta1, g.delta1 ** (g.alpha1 - 1.0),
            g.b2, g.alpha2, g.delta2, g.delta2 ** (g.alpha2 - 1.0),
            g.k0, g.alpha, g.delta, g.delta ** (g.alpha - 1.0), g.j_hat]


def pack(p) -> list[float]:
    """The 17 floats of axis x (pack_axis), then those of axis y."""
    return pack_axis(p.controller.x) + pack_axis(p.controller.y)


@kernel
def fal(e: float, alpha: float, delta: float) -> float:
    """Han's fal (eq. 13): |e|^α sign(e) outside ±δ, the line e / δ^(1-α) inside (δ > 0)."""
    if e > delta:
        return e**alpha
    if e < -delta:
        return -((-e) ** alpha)
    return e / delta ** (1.0 - alpha)


@kernel(inline=True)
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


@kernel(inline=True)
def axis_update(c, i, p, j, ref, y, h, substeps):
    """Advance the axis whose state is c[i:i+4] (gains p[j:j+17]) by ``substeps``; return u."""
    z1, z2, z3, u = c[i], c[i + 1], c[i + 2], c[i + 3]
    for _ in range(substeps):
        z1, z2, z3, u = axis_substep(p, j, z1, z2, z3, u, ref, y, h)
    c[i], c[i + 1], c[i + 2], c[i + 3] = z1, z2, z3, u
    return u


@kernel
def reset(c, p, mx, my, rx, ry, wx, wy, wz, ix, iy):
    c[0] = c[1] = mx
    c[2] = c[3] = 0.0
    c[4] = c[5] = my
    c[6] = c[7] = 0.0


@kernel
def update(c, p, cam, rx, ry, mx, my, wx, wy, wz, ix, iy, fdt, h, n, z, lim):
    """Both axes by n substeps; returns the law's command (ux, uy) mm/s of the last substep.

    The u slots keep command.fed of each substep's command, which the next substep's ESO reads:
    with lim's feed flag set the applied command (the anti-windup; the axes advance side by side,
    as the limit couples them), without it the law's own u, the paper's loop."""
    x1, x2, x3, ux = c[0], c[1], c[2], c[3]
    y1, y2, y3, uy = c[4], c[5], c[6], c[7]
    dx, dy = ux, uy
    for _ in range(n):
        x1, x2, x3, dx = axis_substep(p, 0, x1, x2, x3, ux, rx, mx, h)
        y1, y2, y3, dy = axis_substep(p, _AXIS, y1, y2, y3, uy, ry, my, h)
        ux, uy = fed(lim, dx, dy)
    c[0], c[1], c[2], c[3] = x1, x2, x3, ux
    c[4], c[5], c[6], c[7] = y1, y2, y3, uy
    z[0], z[1], z[2], z[3], z[4], z[5] = x1, x2, x3, y1, y2, y3
    return dx, dy


class Axis:
    """One axis's ADRC stepped on its own (tests, tools): the kernel's axis_update, compiled once
    handeye_core.controllers is imported (before, the same source interpreted)."""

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


_AXIS_SLOTS = (
    Slot("r"), Slot("alpha0"), Slot("delta0"),
    Slot("s0", "delta0^(alpha0 - 1), the TD fal's linear-zone slope", ("delta0", "alpha0")),
    Slot("b1"), Slot("alpha1"), Slot("delta1"),
    Slot("s1", "delta1^(alpha1 - 1), the ESO z2 fal's linear-zone slope", ("delta1", "alpha1")),
    Slot("b2"), Slot("alpha2"), Slot("delta2"),
    Slot("s2", "delta2^(alpha2 - 1), the ESO z3 fal's linear-zone slope", ("delta2", "alpha2")),
    Slot("k0"), Slot("alpha"), Slot("delta"),
    Slot("s", "delta^(alpha - 1), the NLSEF fal's linear-zone slope", ("delta", "alpha")),
    Slot("j_hat"),
)
C = CTemplate(SLOTS=(*axis_slots("x", _AXIS_SLOTS), *axis_slots("y", _AXIS_SLOTS)), LAW=r"""
#define AXIS 17 /* packed floats per axis */

/* adrc.axis_substep: one Euler substep of the axis with gains p[j..j+16], state z[0..2] and the
 * u its ESO was fed; returns the new u */
static double axis_substep(const double *p, int j, double *z, double u, double ref, double y,
                           double h)
{
    const double r = p[j], a0 = p[j + 1], d0 = p[j + 2], s0 = p[j + 3];
    const double b1 = p[j + 4], a1 = p[j + 5], d1 = p[j + 6], s1 = p[j + 7];
    const double b2 = p[j + 8], a2 = p[j + 9], d2 = p[j + 10], s2 = p[j + 11];
    const double k0 = p[j + 12], a = p[j + 13], d = p[j + 14], s = p[j + 15], jh = p[j + 16];
    double z1 = z[0], z2 = z[1], z3 = z[2];
    double e, f0, f1, f2, f, n1, n2, n3;
    /* fal inlined, in the order of eq. 12 */
    e = z1 - ref;
    f0 = e > d0 ? pow(e, a0) : (e < -d0 ? -pow(-e, a0) : e * s0);
    e = z2 - y;
    f1 = e > d1 ? pow(e, a1) : (e < -d1 ? -pow(-e, a1) : e * s1);
    f2 = e > d2 ? pow(e, a2) : (e < -d2 ? -pow(-e, a2) : e * s2);
    n1 = z1 - h * r * f0;
    n2 = z2 + h * (z3 - b1 * f1 + jh * u);
    n3 = z3 - h * b2 * f2;
    z[0] = n1;
    z[1] = n2;
    z[2] = n3;
    e = n1 - n2;
    f = e > d ? pow(e, a) : (e < -d ? -pow(-e, a) : e * s);
    return k0 * f - n3 / jh;
}

/* adrc.reset: at rest on the measurement (z1 = z2 = pm, z3 = 0, u = 0) */
static void reset(double *c, const double *p, double mx, double my, double rx, double ry)
{
    (void)p;
    (void)rx;
    (void)ry;
    c[0] = c[1] = mx;
    c[2] = c[3] = 0.0;
    c[4] = c[5] = my;
    c[6] = c[7] = 0.0;
}

/* adrc.update: both axes by n substeps; the law's command (dx, dy) mm/s of the last substep.
 * The u slots keep fed() of each substep's u, which the next substep's ESO reads (the applied
 * command under the feed flag: the anti-windup). */
static void update(double *c, const double *p, double rx, double ry, double mx, double my,
                   double fdt, double h, int n, const double *lim, double *dx, double *dy)
{
    double ux = c[3], uy = c[7];
    int k;
    (void)fdt;
    *dx = ux;
    *dy = uy;
    for (k = 0; k < n; k++) {
        *dx = axis_substep(p, 0, &c[0], ux, rx, mx, h);
        *dy = axis_substep(p, AXIS, &c[4], uy, ry, my, h);
        fed(lim, *dx, *dy, &ux, &uy);
    }
    c[3] = ux;
    c[7] = uy;
}
""")
