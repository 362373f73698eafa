"""Uncalibrated IBVS: the IBVS law (ibvs.py) on an online Broyden (or RLS) estimate Ĵ.

Ĵ starts at j0 and is corrected whenever the hand has moved at least min_step_mm since the last
correction, with Δq the hand's motion over the driven axes (known to the robot) and Δp the change
of the measurement over that interval:
  forgetting = 1: Ĵ += β (Δp - Ĵ Δq) Δqᵀ / (Δqᵀ Δq)                           (Broyden)
  forgetting λ < 1: Ĵ += β (Δp - Ĵ Δq) (P Δq)ᵀ / (λ + Δqᵀ P Δq),
                    P = (P - P Δq Δqᵀ P / (λ + Δqᵀ P Δq)) / λ, P_0 = rls_p0 I    (RLS form)
The correction comes first in a frame, then the feed-forward and the law. Trace columns as ibvs.
"""

from __future__ import annotations

from ..jit import njit
from ..laws import facts
from ..params import BroydenParams, Preset
from .ibvs import TRACE, feedforward, solve

FACTS = facts("broyden")
STATE = ("J11", "J12", "J21", "J22", "ff_rx", "ff_ry", "ff_vx", "ff_vy", "P11", "P12", "P22",
         "q_ref_a", "q_ref_b", "p_ref_x", "p_ref_y", "updates")


def pack(p: Preset) -> list[float]:
    c = p.controller.broyden
    return [c.gain, float(c.feedforward), c.update_gain, c.min_step_mm**2, c.forgetting,
            c.rls_p0, *(float(v) for v in c.j0)]


@njit(cache=True)
def reset(c, p, mx, my, rx, ry, wx, wy, wz, ix, iy):
    c[4], c[5], c[6], c[7] = rx, ry, 0.0, 0.0
    c[0], c[1], c[2], c[3] = p[6], p[7], p[8], p[9]
    c[8], c[9], c[10] = p[5], 0.0, p[5]
    w = (wx, wy, wz)
    c[11], c[12] = w[ix], w[iy]
    c[13], c[14] = mx, my
    c[15] = 0.0


@njit(cache=True, inline="always")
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


@njit(cache=True)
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


def _law():
    from . import Law

    return Law.from_facts(FACTS, BroydenParams, pack, STATE, TRACE, reset, update)


LAW = _law()
