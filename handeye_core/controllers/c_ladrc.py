"""The C template of the LADRC (controllers/ladrc.py and the feed-forward of controllers/ibvs.py),
line by line, in the same order of floating-point operations (see c_adrc.py)."""

from __future__ import annotations

from ..lawkit import Slot, axis_slots

_AXIS = (
    Slot("l1", "2 omega_o, the Euler ESO's gain on the output error", ("omega_o",)),
    Slot("l2", "omega_o^2, the Euler ESO's disturbance gain", ("omega_o",)),
    Slot("omega_c"), Slot("b0"),
    Slot("k1", "1 - exp(-2 omega_o H), the zoh ESO's gain on the output error", ("omega_o",)),
    Slot("k2", "(1 - exp(-omega_o H))^2 / H, the zoh ESO's disturbance gain", ("omega_o",)),
)
#: What each packed float of ladrc.pack() is, in its order.
SLOTS: tuple[Slot, ...] = (Slot("feedforward"),
                           Slot("zoh", '1 if discretisation = "zoh" (the exact observer), 0 if '
                                '"euler"', ("discretisation",)),
                           *axis_slots("x", _AXIS), *axis_slots("y", _AXIS))

LAW = r"""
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
        if (lim[5] != 0.0) {
            limit(lim, *dx, *dy, &ux, &uy);
        } else {
            ux = *dx;
            uy = *dy;
        }
    }
    c[2] = ux;
    c[3] = rx;
    c[6] = uy;
    c[7] = ry;
}
"""
