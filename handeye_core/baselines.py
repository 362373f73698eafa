"""Baseline controllers to compare ADRC against: calibrated IBVS, Broyden IBVS and linear ADRC.

All three command the two driven robot axes (``robot.axis_map``; the third robot axis is held at
zero velocity by the plant), so every Jacobian here is the 2x2 block of those two columns:
J = dp/dq with p the image position (px) and q = (W[axis_map[0]], W[axis_map[1]]) (mm).

The error is measured on the (noisy, delayed) measurement p_m, e = p_m - p*. The optional
feed-forward v* is the target's image velocity estimated from the target samples as a real system
would: v*_k = (p*_k - p*_{k-1}) / frame period (0 at the first frame).

- ``ibvs``: u = J(W)⁻¹ (-λ e + v*) with the Jacobian at the hand's current position W (closed
  form, camera.py) of the camera it was calibrated on: the true simulated camera by default, so
  its e obeys de/dt = -λ e on a still target, or ``controller.ibvs.calibration`` when given (the
  robustness study keeps it at the nominal camera while the true camera moves).
- ``broyden``: the same law with an estimate Ĵ instead of J(W). Ĵ starts at j0 and is corrected
  whenever the hand has moved at least min_step_mm since the last correction, with Δq the hand's
  motion (known to the robot) and Δp the change of the measurement over that interval:
  forgetting = 1: Ĵ += β (Δp - Ĵ Δq) Δqᵀ / (Δqᵀ Δq)                           (Broyden)
  forgetting λ < 1: Ĵ += β (Δp - Ĵ Δq) (P Δq)ᵀ / (λ + Δqᵀ P Δq),
                    P = (P - P Δq Δqᵀ P / (λ + Δqᵀ P Δq)) / λ, P_0 = rls_p0 I    (RLS form)
  If Ĵ becomes singular (|det| < 1e-12 px²/mm²) the command is 0 for that frame.
- ``ladrc``: per image axis, plant dp/dt = b0 u + f with f the total disturbance. ESO with
  observer bandwidth ω_o (gains l1 = 2 ω_o, l2 = ω_o²), Euler substeps of h like the ADRC:
  1. e = z1 - y;  dz1 = z2 + b0 u - l1 e;  dz2 = -l2 e   (from the state and the previous u)
  2. z1 += h dz1;  z2 += h dz2
  3. u = (ω_c (p* - z1) [+ v*] - z2) / b0
  It starts at rest on the first measurement: z1 = y, z2 = 0, u = 0.

Trace columns z1..z3 (per axis) of the baselines:
- ibvs / broyden: z1_x, z2_x = J11, J12 and z1_y, z2_y = J21, J22 of the Jacobian used
  (true, or the estimate), px/mm; z3_x, z3_y = the feed-forward v* in use (0 without), px/s.
- ladrc: z1 = the reference p* (LADRC has no tracking differentiator), z2 = the ESO estimate of
  the position (px), z3 = the ESO estimate of the total disturbance (px/s) — the same meaning as
  ADRC's z1, z2, z3.

State is plain floats: a baseline step costs about as much as an ADRC step.
"""

from __future__ import annotations

from .camera import Camera
from .params import LadrcAxisGains, Preset
from .plant import AXIS_INDEX

#: |det Ĵ| below which the Broyden law gives no command (px²/mm²).
SINGULAR_DET = 1e-12


class _ImageFeedForward:
    """v* = (p*_k - p*_{k-1}) / frame period from the target samples (0 at the first frame);
    always 0 while ``enabled`` is False."""

    def __init__(self) -> None:
        self.enabled = False
        self.rx = self.ry = 0.0
        self.vx = self.vy = 0.0

    def reset(self, rx: float, ry: float) -> None:
        self.rx, self.ry = rx, ry
        self.vx = self.vy = 0.0

    def update(self, rx: float, ry: float, frame_dt: float) -> tuple[float, float]:
        if self.enabled:
            self.vx, self.vy = (rx - self.rx) / frame_dt, (ry - self.ry) / frame_dt
        else:  # also after a live switch-off
            self.vx = self.vy = 0.0
        self.rx, self.ry = rx, ry
        return self.vx, self.vy


class Ibvs:
    """Calibrated IBVS: u = J(W)⁻¹ (-λ (p_m - p*) + v*) with the true 2x2 Jacobian."""

    def __init__(self, preset: Preset, camera: Camera):
        self.ff = _ImageFeedForward()
        self.j = (0.0, 0.0, 0.0, 0.0)
        self.set_params(preset, camera)

    def set_params(self, preset: Preset, camera: Camera) -> None:
        """Use new gains and a new camera from the next update on."""
        p = preset.controller.ibvs
        self.gain, self.ff.enabled = p.gain, p.feedforward
        self.frame_dt = preset.frame_dt_s
        ix, iy = (AXIS_INDEX[a] for a in preset.robot.axis_map)
        camera = self.model_camera(preset, camera)
        R = camera.R
        # Rows of R as floats, and the two driven columns: J = f (R_i - (X_i/Z) R_2) / Z.
        self._r = tuple(float(v) for v in R.ravel())
        self._cols = (ix, iy)
        self._t = tuple(float(v) for v in camera.t)
        self._f = (camera.fx, camera.fy)

    @staticmethod
    def model_camera(preset: Preset, camera: Camera) -> Camera:
        """The camera the IBVS believes in: its calibration if the preset gives one, else the
        true camera (a perfect calibration)."""
        calibration = preset.controller.ibvs.calibration
        return camera if calibration is None else Camera.from_params(calibration)

    def jacobian(self, wx: float, wy: float, wz: float) -> tuple[float, float, float, float]:
        """(J11, J12, J21, J22) px/mm at hand position W over the driven axes, of the model
        camera (the true one unless calibrated on another)."""
        r = self._r
        t0, t1, t2 = self._t
        fx, fy = self._f
        X = r[0] * wx + r[1] * wy + r[2] * wz + t0
        Y = r[3] * wx + r[4] * wy + r[5] * wz + t1
        Z = r[6] * wx + r[7] * wy + r[8] * wz + t2
        a, b = self._cols
        xz, yz = X / Z, Y / Z
        return (fx * (r[a] - xz * r[6 + a]) / Z, fx * (r[b] - xz * r[6 + b]) / Z,
                fy * (r[3 + a] - yz * r[6 + a]) / Z, fy * (r[3 + b] - yz * r[6 + b]) / Z)

    def reset(self, mx: float, my: float, rx: float, ry: float,
              wx: float, wy: float, wz: float) -> None:
        """Start at rest on the first measurement and target sample."""
        self.ff.reset(rx, ry)

    def update(self, rx: float, ry: float, mx: float, my: float,
               wx: float, wy: float, wz: float) -> tuple[float, float]:
        """Command (u_x, u_y) mm/s on the driven axes for this frame."""
        vx, vy = self.ff.update(rx, ry, self.frame_dt)
        self.j = j = self.jacobian(wx, wy, wz)
        return _solve(j, vx - self.gain * (mx - rx), vy - self.gain * (my - ry))

    def states(self) -> tuple[float, float, float, float, float, float]:
        """Trace columns (z1_x, z2_x, z3_x, z1_y, z2_y, z3_y), see the module docstring."""
        j = self.j
        return j[0], j[1], self.ff.vx, j[2], j[3], self.ff.vy


def _solve(j: tuple[float, float, float, float], bx: float, by: float) -> tuple[float, float]:
    """J⁻¹ b for a 2x2 J = (a, b, c, d); (0, 0) when J is singular."""
    a, b, c, d = j
    det = a * d - b * c
    if not abs(det) >= SINGULAR_DET:
        return 0.0, 0.0
    return (d * bx - b * by) / det, (a * by - c * bx) / det


class Broyden(Ibvs):
    """Uncalibrated IBVS: the IBVS law on a Broyden (or RLS) estimate Ĵ of the Jacobian."""

    @staticmethod
    def model_camera(preset: Preset, camera: Camera) -> Camera:
        return camera  # no camera model: Ĵ starts at j0 and learns from the motion

    def set_params(self, preset: Preset, camera: Camera) -> None:
        super().set_params(preset, camera)
        p = preset.controller.broyden
        self.gain, self.ff.enabled = p.gain, p.feedforward
        self.beta, self.min_step2 = p.update_gain, p.min_step_mm**2
        self.lam, self.p0 = p.forgetting, p.rls_p0
        self.j0 = tuple(float(v) for v in p.j0)

    def reset(self, mx: float, my: float, rx: float, ry: float,
              wx: float, wy: float, wz: float) -> None:
        """Start from j0 with the first measurement and hand position as the reference."""
        self.ff.reset(rx, ry)
        self.j = self.j0
        self.P = (self.p0, 0.0, self.p0)  # P11, P12, P22 (symmetric)
        self._q_ref = self._driven(wx, wy, wz)
        self._p_ref = (mx, my)
        self.updates = 0

    def _driven(self, wx: float, wy: float, wz: float) -> tuple[float, float]:
        w = (wx, wy, wz)
        return w[self._cols[0]], w[self._cols[1]]

    def update(self, rx: float, ry: float, mx: float, my: float,
               wx: float, wy: float, wz: float) -> tuple[float, float]:
        qx, qy = self._driven(wx, wy, wz)
        dqx, dqy = qx - self._q_ref[0], qy - self._q_ref[1]
        dq2 = dqx * dqx + dqy * dqy
        if dq2 >= self.min_step2 and dq2 > 0.0:
            self._correct(dqx, dqy, mx - self._p_ref[0], my - self._p_ref[1], dq2)
            self._q_ref, self._p_ref = (qx, qy), (mx, my)
        vx, vy = self.ff.update(rx, ry, self.frame_dt)
        return _solve(self.j, vx - self.gain * (mx - rx), vy - self.gain * (my - ry))

    def _correct(self, dqx: float, dqy: float, dpx: float, dpy: float, dq2: float) -> None:
        """One Broyden (or RLS) correction of Ĵ from the motion Δq (mm) and image change Δp (px)."""
        a, b, c, d = self.j
        rx = dpx - (a * dqx + b * dqy)  # secant residual Δp - Ĵ Δq, px
        ry = dpy - (c * dqx + d * dqy)
        if self.lam >= 1.0:
            gx, gy = self.beta * dqx / dq2, self.beta * dqy / dq2
        else:
            p11, p12, p22 = self.P
            sx, sy = p11 * dqx + p12 * dqy, p12 * dqx + p22 * dqy  # P Δq
            den = self.lam + dqx * sx + dqy * sy
            gx, gy = self.beta * sx / den, self.beta * sy / den
            self.P = ((p11 - sx * sx / den) / self.lam, (p12 - sx * sy / den) / self.lam,
                      (p22 - sy * sy / den) / self.lam)
        self.j = (a + rx * gx, b + rx * gy, c + ry * gx, d + ry * gy)
        self.updates += 1


class LadrcAxis:
    """Linear ADRC of one image axis (Gao): 2-state ESO and u = (ω_c (p* - z1) + ff - z2) / b0."""

    def __init__(self, gains: LadrcAxisGains):
        self.z1 = self.z2 = self.u = self.ref = 0.0
        self.set_gains(gains)

    def set_gains(self, gains: LadrcAxisGains) -> None:
        """Use new gains from the next update on; the state carries over."""
        self.gains = gains
        self.l1, self.l2 = 2.0 * gains.omega_o, gains.omega_o**2
        self.wc, self.b0 = gains.omega_c, gains.b0

    def reset(self, y: float) -> None:
        """Start at rest on the measurement y."""
        self.z1, self.z2, self.u = y, 0.0, 0.0

    def update(self, ref: float, y: float, h: float, substeps: int = 1, ff: float = 0.0) -> float:
        """Advance by ``substeps`` Euler steps of h s (measurement held); return u, mm/s."""
        l1, l2, wc, b0 = self.l1, self.l2, self.wc, self.b0
        z1, z2, u = self.z1, self.z2, self.u
        for _ in range(substeps):
            e = z1 - y
            z1, z2 = z1 + h * (z2 + b0 * u - l1 * e), z2 - h * l2 * e
            u = (wc * (ref - z1) + ff - z2) / b0
        self.z1, self.z2, self.u, self.ref = z1, z2, u, ref
        return u


class Ladrc:
    """Two independent LADRCs, image x on the first driven robot axis and y on the second."""

    def __init__(self, preset: Preset, camera: Camera):
        self.ff = _ImageFeedForward()
        self.ax = LadrcAxis(preset.controller.ladrc.x)
        self.ay = LadrcAxis(preset.controller.ladrc.y)
        self.set_params(preset, camera)

    def set_params(self, preset: Preset, camera: Camera) -> None:
        p = preset.controller.ladrc
        self.ax.set_gains(p.x)
        self.ay.set_gains(p.y)
        self.ff.enabled = p.feedforward
        self.frame_dt = preset.frame_dt_s
        self.substeps = preset.controller.substeps
        self.h = preset.frame_dt_s / preset.controller.substeps

    def reset(self, mx: float, my: float, rx: float, ry: float,
              wx: float, wy: float, wz: float) -> None:
        self.ff.reset(rx, ry)
        self.ax.reset(mx)
        self.ay.reset(my)

    def update(self, rx: float, ry: float, mx: float, my: float,
               wx: float, wy: float, wz: float) -> tuple[float, float]:
        vx, vy = self.ff.update(rx, ry, self.frame_dt)
        return (self.ax.update(rx, mx, self.h, self.substeps, vx),
                self.ay.update(ry, my, self.h, self.substeps, vy))

    def states(self) -> tuple[float, float, float, float, float, float]:
        ax, ay = self.ax, self.ay
        return ax.ref, ax.z1, ax.z2, ay.ref, ay.z1, ay.z2


Baseline = Ibvs | Broyden | Ladrc


def make_baseline(preset: Preset, camera: Camera) -> Baseline | None:
    """The baseline controller controller.kind names, or None for ADRC."""
    kind = preset.controller.kind
    if kind == "ibvs":
        return Ibvs(preset, camera)
    if kind == "broyden":
        return Broyden(preset, camera)
    if kind == "ladrc":
        return Ladrc(preset, camera)
    return None
