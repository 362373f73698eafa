"""The C template of the ADRC (controllers/adrc.py), line by line.

The C below mirrors ``axis_substep``, ``reset`` and ``update`` of controllers/adrc.py statement by
statement and in the same order of floating-point operations (C's left-to-right evaluation of
``h * r * f0`` and ``z3 - b1 * f1 + jh * u`` is Python's), so that compiled without contraction
(-ffp-contract=off) it gives the kernel's numbers. ``**`` is numba's llvm.pow, a call of libm's
pow; here it is pow. The kernel's arguments that this law never reads (camera, hand, axis map,
trace columns) are left out.
"""

from __future__ import annotations

from ..lawkit import Slot, axis_slots

_AXIS = (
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
#: What each packed float of adrc.pack() is, in its order: axis x, then axis y.
SLOTS: tuple[Slot, ...] = axis_slots("x", _AXIS) + axis_slots("y", _AXIS)

LAW = r"""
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
 * With the feed flag lim[5] each substep's u goes through limit() before the next substep's ESO
 * reads it (the anti-windup), so the u slots hold the applied command. */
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
        if (lim[5] != 0.0) {
            limit(lim, *dx, *dy, &ux, &uy);
        } else {
            ux = *dx;
            uy = *dy;
        }
    }
    c[3] = ux;
    c[7] = uy;
}
"""
