"""Calibrated IBVS: u = J(W)⁻¹ (-λ (p_m - p*) + v*) with the 2x2 image Jacobian of its camera.

J is the Jacobian of the camera IBVS was calibrated on (controller.ibvs.calibration; by default
the true simulated camera) at the hand's current position W over the two driven
robot axes (robot.axis_map): J = f (R_i - (X_i / Z) R_2) / Z, so the error obeys de/dt = -λ e on
a still target. The optional feed-forward v* is the target's image velocity estimated from the
target samples as a real system would: v*_k = (p*_k - p*_{k-1}) / frame period (0 at the first
frame and whenever feedforward is off). When |det J| < SINGULAR_DET the command is 0.

Trace columns: z1_x, z2_x = J11, J12 and z1_y, z2_y = J21, J22 of the Jacobian used, px/mm;
z3_x, z3_y = the feed-forward v* in use (0 without), px/s.
"""

from __future__ import annotations

from ..jit import njit
from ..laws import facts
from ..params import IbvsParams, Preset

FACTS = facts("ibvs")
STATE = ("J11", "J12", "J21", "J22", "ff_rx", "ff_ry", "ff_vx", "ff_vy")
TRACE = ("J11", "J12", "v*_x", "J21", "J22", "v*_y")
SINGULAR_DET = 1e-12  # |det J| below which the law gives no command, px²/mm²


def pack(p: Preset) -> list[float]:
    """gain, feedforward, then the calibration camera (flag 1 and R row-major, t, fx, fy) when
    controller.ibvs.calibration is given, else flag 0 (the true camera is used)."""
    c = p.controller.ibvs
    out = [c.gain, float(c.feedforward)]
    if c.calibration is None:
        return out + [0.0]
    from ..camera import Camera

    cam = Camera.from_params(c.calibration)
    return out + [1.0, *cam.R.ravel().tolist(), *cam.t.tolist(), cam.fx, cam.fy]


@njit(cache=True, inline="always")
def feedforward(c, i, enabled, rx, ry, fdt):
    """v* from the target samples (state c[i:i+4] = last rx, ry, vx, vy); returns (vx, vy)."""
    if enabled:
        c[i + 2], c[i + 3] = (rx - c[i]) / fdt, (ry - c[i + 1]) / fdt
    else:  # also after a live switch-off
        c[i + 2] = c[i + 3] = 0.0
    c[i], c[i + 1] = rx, ry
    return c[i + 2], c[i + 3]


@njit(cache=True, inline="always")
def jacobian(cam, wx, wy, wz, a, b):
    """True (J11, J12, J21, J22) px/mm at W over driven axes a, b (cam: R row-major, t, fx, fy)."""
    X = cam[0] * wx + cam[1] * wy + cam[2] * wz + cam[9]
    Y = cam[3] * wx + cam[4] * wy + cam[5] * wz + cam[10]
    Z = cam[6] * wx + cam[7] * wy + cam[8] * wz + cam[11]
    fx, fy = cam[12], cam[13]
    xz, yz = X / Z, Y / Z
    return (fx * (cam[a] - xz * cam[6 + a]) / Z, fx * (cam[b] - xz * cam[6 + b]) / Z,
            fy * (cam[3 + a] - yz * cam[6 + a]) / Z, fy * (cam[3 + b] - yz * cam[6 + b]) / Z)


@njit(cache=True, inline="always")
def solve(a, b, c, d, bx, by):
    """J⁻¹ b for J = (a, b, c, d); (0, 0) when J is singular."""
    det = a * d - b * c
    if not abs(det) >= SINGULAR_DET:
        return 0.0, 0.0
    return (d * bx - b * by) / det, (a * by - c * bx) / det


@njit(cache=True)
def reset(c, p, mx, my, rx, ry, wx, wy, wz, ix, iy):
    c[4], c[5], c[6], c[7] = rx, ry, 0.0, 0.0


@njit(cache=True)
def update(c, p, cam, rx, ry, mx, my, wx, wy, wz, ix, iy, fdt, h, n, z, lim):
    gain = p[0]
    vx, vy = feedforward(c, 4, p[1] != 0.0, rx, ry, fdt)
    seen = p[3:17] if p[2] != 0.0 else cam  # calibrated on another camera (ibvs.calibration)
    j11, j12, j21, j22 = jacobian(seen, wx, wy, wz, ix, iy)
    c[0], c[1], c[2], c[3] = j11, j12, j21, j22
    z[0], z[1], z[2], z[3], z[4], z[5] = j11, j12, vx, j21, j22, vy
    return solve(j11, j12, j21, j22, vx - gain * (mx - rx), vy - gain * (my - ry))


def _law():
    from . import Law

    return Law.from_facts(FACTS, IbvsParams, pack, STATE, TRACE, reset, update)


LAW = _law()
