"""The C template of the LADRC (controllers/ladrc.py and the feed-forward of controllers/ibvs.py),
line by line, in the same order of floating-point operations (see c_adrc.py)."""

from __future__ import annotations

from .c_slots import Slot, axis_slots

_AXIS = (
    Slot("l1", "2 omega_o, the ESO's gain on the output error", ("omega_o",)),
    Slot("l2", "omega_o^2, the ESO's disturbance gain", ("omega_o",)),
    Slot("omega_c"), Slot("b0"),
)
#: What each packed float of ladrc.pack() is, in its order.
SLOTS: tuple[Slot, ...] = (Slot("feedforward"),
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

/* ladrc.axis_update: advance the axis whose state is c[i..i+3] (gains p[j..j+3]) by substeps */
static double axis_update(double *c, int i, const double *p, int j, double ref, double y,
                          double h, int substeps, double ff)
{
    const double l1 = p[j], l2 = p[j + 1], wc = p[j + 2], b0 = p[j + 3];
    double z1 = c[i], z2 = c[i + 1], u = c[i + 2];
    double e, n1, n2;
    int k;
    for (k = 0; k < substeps; k++) {
        e = z1 - y;
        n1 = z1 + h * (z2 + b0 * u - l1 * e);
        n2 = z2 - h * l2 * e;
        z1 = n1;
        z2 = n2;
        u = (wc * (ref - z1) + ff - z2) / b0;
    }
    c[i] = z1;
    c[i + 1] = z2;
    c[i + 2] = u;
    c[i + 3] = ref;
    return u;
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

/* ladrc.update: the feed-forward, then x and y; returns the command (ux, uy) mm/s */
static void update(double *c, const double *p, double rx, double ry, double mx, double my,
                   double fdt, double h, int n, double *ux, double *uy)
{
    double vx, vy, ref, y, ff, u;
    int a;
    feedforward(c, 8, p[0] != 0.0, rx, ry, fdt, &vx, &vy);
    *ux = *uy = 0.0;
    for (a = 0; a < 2; a++) {
        ref = a == 0 ? rx : ry;
        y = a == 0 ? mx : my;
        ff = a == 0 ? vx : vy;
        u = axis_update(c, 4 * a, p, 1 + 4 * a, ref, y, h, n, ff);
        if (a == 0) {
            *ux = u;
        } else {
            *uy = u;
        }
    }
}
"""
