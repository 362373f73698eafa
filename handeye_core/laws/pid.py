"""PID per image axis, with the ADRC's Jacobian estimate Ĵ: a baseline, written as one module.

Per axis, once per camera frame of T = frame period seconds (controller.substeps is not read):

    e_k = p*_k - p_k                                         image error, px
    D_k = (T_f D_{k-1} + K_d (e_k - e_{k-1})) / (T_f + T)     filtered derivative, px/s
    v_k = K_p e_k + K_i T Σ_{j<=k} e_j + D_k                  the image velocity asked, px/s
    u_k = v_k / Ĵ                                             the command, mm/s

D is backward Euler of K_d s / (T_f s + 1) (T_f = 0: the plain difference), the integral
I_k = I_{k-1} + K_i T e_k backward Euler of K_i / s. It starts at rest on the first measurement
and target: e_{-1} = p*_0 - p_0 (no derivative kick), D = I = 0.

Anti-windup (controller.feed_applied, on by default): when the command applied last frame a
(the law's u through the loop's command limits, command.py, or what the robot reported through
Controller.applied) is not the law's own u, the integral is first set to what makes the sum
equal the applied command, I_{k-1} = Ĵ a - K_p e_{k-1} - D_{k-1} (back-calculation), so a clipped
command winds nothing up, as the ADRC's observer is fed the applied command (adrc.py). Where no
limit acts the law is the plain PID above, bit for bit; without feed_applied it always is.

On the plant dp/dt = J u with Ĵ = J and a still target, the proportional part alone gives
e_{k+1} = (1 - K_p T) e_k (tests/test_pid.py checks it, and the law against python-control's
discrete PID).

Trace columns: e (px), D and I (px/s), per axis.
"""

from __future__ import annotations

from pydantic import Field, field_validator

from ..lawkit import CTemplate, LawFacts, Slot, axis_slots, compiled_name, kernel
from ..section import GAIN_MAX, JACOBIAN_MAX, Section, nonzero, param

FACTS = LawFacts("pid", -1, "controller.pid", "pid (per-axis PID baseline)", image_only=True,
                 tune=("controller.pid.*.kp", "controller.pid.*.ki", "controller.pid.*.kd",
                       "controller.pid.*.tf_s"),
                 jacobian=("x.j_hat", "y.j_hat"))
#: Per axis: the last e (px), D and I (px/s), the law's own u and the applied u (mm/s).
STATE = ("e_x", "d_x", "i_x", "own_x", "u_x", "e_y", "d_y", "i_y", "own_y", "u_y")
TRACE = ("e_x", "D_x", "I_x", "e_y", "D_y", "I_y")
AXIS = 5  # packed floats per axis: kp, ki, kd, tf_s, j_hat

fed = compiled_name("command", "fed")


class PidAxisGains(Section):
    """The PID of one image axis (see handeye_core/laws/pid.py)."""

    kp: float = param(4.0, "proportional gain: image velocity asked per px of error", "1/s",
                      gt=0, le=GAIN_MAX, ui=(0.1, 500.0, 0.1), log=True)
    ki: float = param(20.0, "integral gain: image velocity asked per px s of summed error",
                      "1/s^2", ge=0, le=GAIN_MAX, ui=(0.0, 200.0, 0.1))
    kd: float = param(0.01, "derivative gain, dimensionless: px/s asked per px/s of error change",
                      "1", ge=0, le=GAIN_MAX, ui=(0.0, 2.0, 0.001))
    tf_s: float = param(0.05, "time constant of the derivative's first-order filter; 0 = the "
                        "plain frame-to-frame difference", "s", ge=0, le=1000.0,
                        ui=(0.0, 0.5, 0.001))
    j_hat: float = param(0.5, "estimate of the diagonal image Jacobian entry (J11 or J22)",
                         "px/mm", ge=-JACOBIAN_MAX, le=JACOBIAN_MAX, ui=(-3.0, 3.0, 0.01))

    _j_hat_not_zero = field_validator("j_hat")(nonzero("u = v / j_hat"))


class PidParams(Section):
    """PID per image axis (kind = "pid"): u = (Kp e + Ki ∫e + Kd ė filtered) / Ĵ."""

    x: PidAxisGains = Field(default_factory=PidAxisGains, description="PID of image axis x")
    y: PidAxisGains = Field(default_factory=PidAxisGains, description="PID of image axis y")


MODEL = PidParams


def pack(preset) -> list[float]:
    """kp, ki, kd, tf_s, j_hat of x, then of y."""
    c = preset.controller.pid
    return [float(v) for g in (c.x, c.y) for v in (g.kp, g.ki, g.kd, g.tf_s, g.j_hat)]


@kernel(inline=True)
def axis_step(p, j, c, i, ref, y, fdt):
    """One frame of the axis with gains p[j:j+AXIS] and state c[i:i+5] (e, D, I, own u, applied
    u): stores the new e, D, I and own u, returns the law's command u mm/s."""
    kp, ki, kd, tf, jh = p[j], p[j + 1], p[j + 2], p[j + 3], p[j + 4]
    if c[i + 4] != c[i + 3]:  # the applied command was not the law's: the back-calculation
        c[i + 2] = jh * c[i + 4] - kp * c[i] - c[i + 1]
    e = ref - y
    d = (tf * c[i + 1] + kd * (e - c[i])) / (tf + fdt)
    integral = c[i + 2] + ki * fdt * e
    u = (kp * e + integral + d) / jh
    c[i], c[i + 1], c[i + 2], c[i + 3] = e, d, integral, u
    return u


@kernel
def reset(c, p, mx, my, rx, ry, wx, wy, wz, ix, iy):
    c[0], c[1], c[2], c[3], c[4] = rx - mx, 0.0, 0.0, 0.0, 0.0
    c[5], c[6], c[7], c[8], c[9] = ry - my, 0.0, 0.0, 0.0, 0.0


@kernel
def update(c, p, cam, rx, ry, mx, my, wx, wy, wz, ix, iy, fdt, h, n, z, lim):
    """Both axes by one frame; returns the law's command (ux, uy) mm/s. The applied slots
    keep command.fed of it (the applied command under lim's feed flag, else the law's own)."""
    ux = axis_step(p, 0, c, 0, rx, mx, fdt)
    uy = axis_step(p, AXIS, c, 5, ry, my, fdt)
    c[4], c[9] = fed(lim, ux, uy)
    z[0], z[1], z[2], z[3], z[4], z[5] = c[0], c[1], c[2], c[5], c[6], c[7]
    return ux, uy


_AXIS_SLOTS = (Slot("kp"), Slot("ki"), Slot("kd"), Slot("tf_s"), Slot("j_hat"))
C = CTemplate(SLOTS=(*axis_slots("x", _AXIS_SLOTS), *axis_slots("y", _AXIS_SLOTS)), LAW=r"""
/* pid.axis_step: one frame of the axis with gains p[j..j+4] and state c[i..i+4] (e, D, I, own u,
 * applied u); stores the new e, D, I and own u, returns the law's command u */
static double axis_step(const double *p, int j, double *c, int i, double ref, double y,
                        double fdt)
{
    const double kp = p[j], ki = p[j + 1], kd = p[j + 2], tf = p[j + 3], jh = p[j + 4];
    double e, d, integral, u;
    if (c[i + 4] != c[i + 3]) { /* the applied command was not the law's: the back-calculation */
        c[i + 2] = jh * c[i + 4] - kp * c[i] - c[i + 1];
    }
    e = ref - y;
    d = (tf * c[i + 1] + kd * (e - c[i])) / (tf + fdt);
    integral = c[i + 2] + ki * fdt * e;
    u = (kp * e + integral + d) / jh;
    c[i] = e;
    c[i + 1] = d;
    c[i + 2] = integral;
    c[i + 3] = u;
    return u;
}

/* pid.reset: at rest on the measurement and the target (no derivative kick) */
static void reset(double *c, const double *p, double mx, double my, double rx, double ry)
{
    int k;
    (void)p;
    for (k = 0; k < 10; k++) {
        c[k] = 0.0;
    }
    c[0] = rx - mx;
    c[5] = ry - my;
}

/* pid.update: both axes by one frame; the law's command (dx, dy) mm/s, the applied slots keep
 * fed() of it (the anti-windup) */
static void update(double *c, const double *p, double rx, double ry, double mx, double my,
                   double fdt, double h, int n, const double *lim, double *dx, double *dy)
{
    (void)h;
    (void)n;
    *dx = axis_step(p, 0, c, 0, rx, mx, fdt);
    *dy = axis_step(p, 5, c, 5, ry, my, fdt);
    fed(lim, *dx, *dy, &c[4], &c[9]);
}
""")
