"""Calibrated IBVS: u = J(W)⁻¹ (-λ (p_m - p*) + v*) with the 2x2 image Jacobian of its camera.

J is the Jacobian of the camera IBVS was calibrated on (controller.ibvs.calibration; by default
the true simulated camera) at the hand's current position W over the two driven
robot axes (robot.axis_map): J = f (R_i - (X_i / Z) R_2) / Z, so the error obeys de/dt = -λ e on
a still target. The optional feed-forward v* is the target's image velocity estimated from the
target samples as a real system would: v*_k = (p*_k - p*_{k-1}) / frame period (0 at the first
frame and whenever feedforward is off). When |det J| < SINGULAR_DET the command is 0.

Its ``feedforward`` and ``solve`` are shared: the Broyden IBVS (broyden.py) and the LADRC's
feed-forward (ladrc.py) import them (controllers/ binds each to its one compiled function).

Trace columns: z1_x, z2_x = J11, J12 and z1_y, z2_y = J21, J22 of the Jacobian used, px/mm;
z3_x, z3_y = the feed-forward v* in use (0 without), px/s. Not exported to C (it needs the
camera model and the hand's position).
"""

from __future__ import annotations

from pydantic import Field

from ..camera_params import CameraParams
from ..lawkit import LawFacts, kernel
from ..section import Section, param


class ImageLawParams(Section):
    """The IBVS law's own gains, shared by the calibrated and the Broyden IBVS."""

    gain: float = param(5.0, "convergence rate λ of the image error", "1/s", gt=0,
                        ui=(0.01, 100.0, 0.01), log=True)
    feedforward: bool = param(False, "add the target's image velocity v*, estimated by a finite "
                              "difference of the target samples")


class IbvsParams(ImageLawParams):
    """Calibrated IBVS (kind = "ibvs"): u = -λ J⁻¹ (p_m - p*) [+ J⁻¹ v*], see baselines.py.

    J is the image Jacobian at the hand's current position, restricted to the two driven robot
    axes (robot.axis_map), so it is 2x2. It is computed from the camera the IBVS was calibrated
    on: ``calibration`` when given (a camera table; only its intrinsics and pose are used), else
    the true simulated camera (a perfect calibration that follows every camera move).
    """

    calibration: CameraParams | None = Field(
        default=None, description="the camera IBVS was calibrated on, a table with the keys of "
        "[camera] (its Jacobian comes from this model); absent = the true camera. The robustness "
        "study sets it to the nominal camera while it moves the true one")


MODEL = IbvsParams
FACTS = LawFacts("ibvs", 1, "controller.ibvs", "ibvs (calibrated)",
                 title="calibrated IBVS baseline", calibration=True)
STATE = ("J11", "J12", "J21", "J22", "ff_rx", "ff_ry", "ff_vx", "ff_vy")
TRACE = ("J11", "J12", "v*_x", "J21", "J22", "v*_y")
SINGULAR_DET = 1e-12  # |det J| below which the law gives no command, px²/mm²
C = None  # not exported: it reads the camera model and the hand's position


def pack(p) -> list[float]:
    """gain, feedforward, then the calibration camera (flag 1 and R row-major, t, fx, fy) when
    controller.ibvs.calibration is given, else flag 0 (the true camera is used)."""
    c = p.controller.ibvs
    out = [c.gain, float(c.feedforward)]
    if c.calibration is None:
        return out + [0.0]
    R, t = c.calibration.pose()
    return out + [1.0, *R.ravel().tolist(), *t.tolist(), float(c.calibration.fx),
                  float(c.calibration.fy)]


@kernel(inline=True)
def feedforward(c, i, enabled, rx, ry, fdt):
    """v* from the target samples (state c[i:i+4] = last rx, ry, vx, vy); returns (vx, vy)."""
    if enabled:
        c[i + 2], c[i + 3] = (rx - c[i]) / fdt, (ry - c[i + 1]) / fdt
    else:  # also after a live switch-off
        c[i + 2] = c[i + 3] = 0.0
    c[i], c[i + 1] = rx, ry
    return c[i + 2], c[i + 3]


@kernel(inline=True)
def jacobian(cam, wx, wy, wz, a, b):
    """True (J11, J12, J21, J22) px/mm at W over driven axes a, b (cam: R row-major, t, fx, fy)."""
    X = cam[0] * wx + cam[1] * wy + cam[2] * wz + cam[9]
    Y = cam[3] * wx + cam[4] * wy + cam[5] * wz + cam[10]
    Z = cam[6] * wx + cam[7] * wy + cam[8] * wz + cam[11]
    fx, fy = cam[12], cam[13]
    xz, yz = X / Z, Y / Z
    return (fx * (cam[a] - xz * cam[6 + a]) / Z, fx * (cam[b] - xz * cam[6 + b]) / Z,
            fy * (cam[3 + a] - yz * cam[6 + a]) / Z, fy * (cam[3 + b] - yz * cam[6 + b]) / Z)


@kernel(inline=True)
def solve(a, b, c, d, bx, by):
    """J⁻¹ b for J = (a, b, c, d); (0, 0) when J is singular."""
    det = a * d - b * c
    if not abs(det) >= SINGULAR_DET:
        return 0.0, 0.0
    return (d * bx - b * by) / det, (a * by - c * bx) / det


@kernel
def reset(c, p, mx, my, rx, ry, wx, wy, wz, ix, iy):
    c[4], c[5], c[6], c[7] = rx, ry, 0.0, 0.0


@kernel
def update(c, p, cam, rx, ry, mx, my, wx, wy, wz, ix, iy, fdt, h, n, z, lim):
    gain = p[0]
    vx, vy = feedforward(c, 4, p[1] != 0.0, rx, ry, fdt)
    seen = p[3:17] if p[2] != 0.0 else cam  # calibrated on another camera (ibvs.calibration)
    j11, j12, j21, j22 = jacobian(seen, wx, wy, wz, ix, iy)
    c[0], c[1], c[2], c[3] = j11, j12, j21, j22
    z[0], z[1], z[2], z[3], z[4], z[5] = j11, j12, vx, j21, j22, vy
    return solve(j11, j12, j21, j22, vx - gain * (mx - rx), vy - gain * (my - ry))
