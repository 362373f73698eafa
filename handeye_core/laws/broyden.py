"""Uncalibrated IBVS: the IBVS law (ibvs.py) on an online Broyden (or RLS) estimate Ĵ.

Ĵ starts at j0 and is corrected whenever the hand has moved at least min_step_mm since the last
correction, with Δq the hand's motion over the driven axes (known to the robot) and Δp the change
of the measurement over that interval:
  forgetting = 1: Ĵ += β (Δp - Ĵ Δq) Δqᵀ / (Δqᵀ Δq)                           (Broyden)
  forgetting λ < 1: Ĵ += β (Δp - Ĵ Δq) (P Δq)ᵀ / (λ + Δqᵀ P Δq),
                    P = (P - P Δq Δqᵀ P / (λ + Δqᵀ P Δq)) / λ, P_0 = rls_p0 I    (RLS form)
The correction comes first in a frame, then the feed-forward and the law. Trace columns as ibvs.
Not exported to C (it reads the hand's position).
"""

from __future__ import annotations

from pydantic import field_validator

from ..lawkit import LawFacts, kernel
from ..section import param
from .ibvs import TRACE, ImageLawParams, feedforward, solve


class BroydenParams(ImageLawParams):
    """Uncalibrated IBVS (kind = "broyden"): the IBVS law (gain, feedforward) on an online
    Broyden estimate of the Jacobian instead of the true one.

    The 2x2 estimate over the driven robot axes starts at j0 and is corrected from the measured
    image motion Δp and the hand's own motion Δq each time the hand has moved min_step_mm since
    the last correction. forgetting = 1 is the plain Broyden update with gain update_gain;
    forgetting < 1 is its recursive-least-squares form with that forgetting factor.
    """

    j0: tuple[float, float, float, float] = param(
        (0.9, 0.0, 0.0, 0.9), "initial Jacobian estimate (J11, J12, J21, J22) over the driven "
        "robot axes", "px/mm")
    update_gain: float = param(0.1, "Broyden update gain β (1 = the full secant correction)", "1",
                               gt=0, le=2.0, ui=(0.001, 2.0, 0.001), log=True)
    min_step_mm: float = param(5.0, "hand motion between two updates of the estimate; larger "
                               "rejects more image noise", "mm", ge=0, ui=(0.0, 50.0, 0.1))
    forgetting: float = param(1.0, "forgetting factor of the RLS form; 1 = plain Broyden", "1",
                              gt=0, le=1.0, ui=(0.5, 1.0, 0.001))
    rls_p0: float = param(1.0, "initial covariance of the RLS form (forgetting < 1), times I",
                          "1/mm^2", gt=0, ui=(0.001, 1000.0, 0.001), log=True)

    @field_validator("j0")
    @classmethod
    def _j0_invertible(cls, value: tuple[float, float, float, float]) -> tuple[float, ...]:
        a, b, c, d = value
        if a * d - b * c == 0.0:
            raise ValueError(f"must be invertible, J11 J22 - J12 J21 != 0 (got {list(value)})")
        return value


MODEL = BroydenParams
FACTS = LawFacts("broyden", 2, "controller.broyden", "broyden (uncalibrated IBVS)",
                 title="uncalibrated (Broyden) IBVS baseline", jacobian=("j0",),
                 jacobian_note="the start of the online estimate")
STATE = ("J11", "J12", "J21", "J22", "ff_rx", "ff_ry", "ff_vx", "ff_vy", "P11", "P12", "P22",
         "q_ref_a", "q_ref_b", "p_ref_x", "p_ref_y", "updates")
C = None  # not exported: it reads the hand's position


def pack(p) -> list[float]:
    """gain, feedforward, update_gain, min_step_mm², forgetting, rls_p0, then j0."""
    c = p.controller.broyden
    return [c.gain, float(c.feedforward), c.update_gain, c.min_step_mm**2, c.forgetting,
            c.rls_p0, *(float(v) for v in c.j0)]


@kernel
def reset(c, p, mx, my, rx, ry, wx, wy, wz, ix, iy):
    c[4], c[5], c[6], c[7] = rx, ry, 0.0, 0.0
    c[0], c[1], c[2], c[3] = p[6], p[7], p[8], p[9]
    c[8], c[9], c[10] = p[5], 0.0, p[5]
    w = (wx, wy, wz)
    c[11], c[12] = w[ix], w[iy]
    c[13], c[14] = mx, my
    c[15] = 0.0


@kernel(inline=True)
def _correct(c, p, dqx, dqy, dpx, dpy, dq2):
    beta, lam = p[2], p[4]
    a, b, cc, d = c[0], c[1], c[2], c[3]
    rx = dpx - (a * dqx + b * dqy)  # secant residual Δp - Ĵ Δq, px
    ry = dpy - (cc * dqx + d * dqy)
    if lam >= 1.0:
        gx, gy = beta * dqx / dq2, beta * dqy / dq2
    else:
        p11, p12, p22 = c[8], c[9], c[10]
        sx, sy = p11 * dqx + p12 * dqy, p12 * dqx + p22 * dqy  # P Δq
        den = lam + dqx * sx + dqy * sy
        gx, gy = beta * sx / den, beta * sy / den
        c[8], c[9], c[10] = ((p11 - sx * sx / den) / lam, (p12 - sx * sy / den) / lam,
                             (p22 - sy * sy / den) / lam)
    c[0], c[1], c[2], c[3] = a + rx * gx, b + rx * gy, cc + ry * gx, d + ry * gy
    c[15] += 1.0


@kernel
def update(c, p, cam, rx, ry, mx, my, wx, wy, wz, ix, iy, fdt, h, n, z, lim):
    w = (wx, wy, wz)
    qx, qy = w[ix], w[iy]
    dqx, dqy = qx - c[11], qy - c[12]
    dq2 = dqx * dqx + dqy * dqy
    if dq2 >= p[3] and dq2 > 0.0:
        _correct(c, p, dqx, dqy, mx - c[13], my - c[14], dq2)
        c[11], c[12], c[13], c[14] = qx, qy, mx, my
    gain = p[0]
    vx, vy = feedforward(c, 4, p[1] != 0.0, rx, ry, fdt)
    z[0], z[1], z[2], z[3], z[4], z[5] = c[0], c[1], vx, c[2], c[3], vy
    return solve(c[0], c[1], c[2], c[3], vx - gain * (mx - rx), vy - gain * (my - ry))
