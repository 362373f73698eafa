"""Frequency response of the closed loop: measured through the kernel; the LADRC's analytic loop.

Measured (:func:`measure`): for every (amplitude, frequency) one run of the preset, all of them one
batch of the compiled kernel (batch.py). The input is either

- ``reference``: the target on a sine along one image axis (scenario.kind = "sine", centred on the
  hand's start so that the loop works about its nominal pose), amplitude in px; the gain is
  px/px;
- ``disturbance``: the target still at the hand's start and one [[disturbance]] event, an input
  sine (events.py) of amplitude A mm/s on the robot axis that drives the image axis, from t = 0
  (phase 0) to the end; the gain is px per mm/s (dB re 1 px/(mm/s)), the phase that of the image
  position against the velocity sine. The preset's own disturbances are left out of both.

After ``settle_s`` the last ``periods`` whole periods of the frames are fitted by least squares
with a constant, the fundamental and the harmonics below the Nyquist rate. The gain and phase are
those of the image position's fundamental over the input's; the distortion is the harmonics' RMS
over the fundamental's (both in the true image position p, noise off unless asked).

Analytic (:func:`ladrc_loop`, LADRC only): the discrete-time loop as python-control LTI systems,
written from the equations of laws/ladrc.py (euler or zoh observer, the substeps, the
feed-forward), the hand (the velocity lag and the integration of the kernel's hand steps, exact
at the frame instants; a disturbance velocity enters as a displacement per frame), the camera
linearised at the start pose (the true 2x2 image Jacobian over
the driven robot axes, with its cross terms) and the measurement delay. The gap between the two
curves is in :class:`BodeResult`. Frequencies above a quarter of the frame rate are refused:
with fewer than four frames a period a fundamental cannot be told from its aliased harmonics.

Pure: numpy, python-control (imported lazily, for the analytic loop) and the core's batch engine.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .batch import run_batch
from .camera import Camera
from .errors import PresetError, Problem
from .limits import MAX_JOB_STEPS, MAX_RECORDED_STEPS, MAX_RUN_STEPS, check_steps, run_steps
from .params import AXIS_INDEX, Preset
from .presets import to_dict
from .status import RunStatus
from .sweep import data_with_values

INPUTS = ("reference", "disturbance")
AXES = ("x", "y")
MAX_HARMONIC = 5  # harmonics fitted (those below the Nyquist rate)
MAX_FREQS = 1000  # frequencies of one sweep
MAX_AMPLITUDES = 20
MAX_DISTURBANCE_MM_S = 1000.0  # a disturbance sine's amplitude, at most
UNITS = {"reference": "px", "disturbance": "mm_s"}  # the input amplitude's unit, per input
GAIN_UNITS = {"reference": "px/px", "disturbance": "px/(mm/s)"}


@dataclass(frozen=True)
class BodeRequest:
    """What to measure: the input, the driven image axis, the amplitudes (px for the reference,
    mm/s for the disturbance), the frequencies (Hz), the settling time (s) before the analysed
    whole periods, and whether noise stays on."""

    input: str = "reference"
    axis: str = "x"
    amplitudes: tuple[float, ...] = (5.0,)
    freqs_hz: tuple[float, ...] = ()
    settle_s: float = 3.0
    periods: int = 4
    noise: bool = False


def parse_freqs(spec: str) -> tuple[float, ...]:
    """``F0:F1:N``: N frequencies Hz from F0 to F1, geometrically spaced (N = 1: F0 alone)."""
    parts = spec.split(":")
    try:
        if len(parts) != 3:
            raise ValueError
        f0, f1, n = float(parts[0]), float(parts[1]), int(parts[2])
    except ValueError:
        raise PresetError([Problem("freqs", repr(spec), "expected F0:F1:N (Hz, Hz, a count), "
                                   "e.g. 0.1:50:20", "--freqs")]) from None
    if not (math.isfinite(f0) and math.isfinite(f1) and 0 < f0 <= f1):
        raise PresetError([Problem("freqs", repr(spec), "need 0 < F0 <= F1 (Hz)", "--freqs")])
    if not 1 <= n <= MAX_FREQS:
        raise PresetError([Problem("freqs", repr(spec), f"N must be 1 to {MAX_FREQS} (got {n})",
                                   "--freqs")])
    if n == 1:
        return (f0,)
    return tuple(float(v) for v in np.geomspace(f0, f1, n))


def default_freqs(preset: Preset, n: int = 16) -> tuple[float, ...]:
    """n frequencies from 0.1 Hz (or fs/1000) to a quarter of the frame rate fs, geometric."""
    top = 0.25 / preset.frame_dt_s
    return tuple(float(v) for v in np.geomspace(min(0.1, top / 100.0), top, n))


def run_length_s(f_hz: float, req: BodeRequest) -> float:
    """The duration of one run: the settling time, then ``periods`` whole periods."""
    return req.settle_s + req.periods / f_hz


def check_request(base: Preset, req: BodeRequest, source: str = "<preset>",
                  max_steps: float = MAX_JOB_STEPS) -> None:
    """Refuse, in one line and before anything runs or is allocated, a request that cannot be
    measured: an unknown input or axis, a non-positive amplitude, a frequency above a quarter of
    the frame rate, too many runs or integration steps (counted, see limits.py)."""
    if req.input not in INPUTS:
        raise PresetError([Problem("input", repr(req.input), f"one of {', '.join(INPUTS)}",
                                   "--input", source=source)])
    if req.axis not in AXES:
        raise PresetError([Problem("axis", repr(req.axis), "one of x, y", "--axis",
                                   source=source)])
    if not req.amplitudes or len(req.amplitudes) > MAX_AMPLITUDES:
        raise PresetError([f"{source}: give 1 to {MAX_AMPLITUDES} amplitudes "
                           f"(got {len(req.amplitudes)})"])
    for a in req.amplitudes:
        if req.input == "reference" and not (math.isfinite(a) and 0 < a <= base.sim.diverge_px):
            raise PresetError([Problem("amplitude_px", f"{a:g}", f"must be > 0 px and at most "
                                       f"sim.diverge_px = {base.sim.diverge_px:g}",
                                       "--amplitude-px", source=source)])
        if req.input == "disturbance" and not (math.isfinite(a) and 0 < a
                                               <= MAX_DISTURBANCE_MM_S):
            raise PresetError([Problem("amplitude_mm_s", f"{a:g}", f"must be > 0 mm/s and at "
                                       f"most {MAX_DISTURBANCE_MM_S:g} mm/s", "--amplitude-mm-s",
                                       source=source)])
    top = 0.25 / base.frame_dt_s
    if not req.freqs_hz or len(req.freqs_hz) > MAX_FREQS:
        raise PresetError([f"{source}: give 1 to {MAX_FREQS} frequencies"])
    for f in req.freqs_hz:
        if not (math.isfinite(f) and 0 < f <= top * (1 + 1e-12)):
            raise PresetError([f"{source}: frequency {f:g} Hz cannot be measured: it must be > 0 "
                               f"and at most a quarter of the frame rate, {top:g} Hz (frame "
                               f"period {base.frame_dt_s:g} s)"])
    if not (math.isfinite(req.settle_s) and req.settle_s >= 0):
        raise PresetError([f"{source}: --settle-s {req.settle_s:g}: must be >= 0 s"])
    if not 1 <= req.periods <= 1000:
        raise PresetError([f"{source}: --periods {req.periods}: must be 1 to 1000"])
    runs = len(req.freqs_hz) * len(req.amplitudes)
    longest = run_steps(run_length_s(min(req.freqs_hz), req), base.sim.dt_s)
    check_steps(f"{source}: bode's longest run", longest, MAX_RUN_STEPS, allow="")  # no flag
    steps = len(req.amplitudes) * sum(run_steps(run_length_s(f, req), base.sim.dt_s)
                                         for f in req.freqs_hz)
    check_steps(f"{source}: bode ({runs} runs)", steps, max_steps)
    frames = len(req.amplitudes) * sum(
        run_steps(run_length_s(f, req), base.frame_dt_s) for f in req.freqs_hz)
    if frames > MAX_RECORDED_STEPS:
        raise PresetError([Problem(
            "freqs", "", f"bode's recorded frames ({runs} runs): {frames:.3g} exceed the limit of "
            f"{MAX_RECORDED_STEPS:.3g} kept in memory; use fewer or higher frequencies, or a "
            "shorter settle time", "--freqs", source=source)])


def member(base: Preset, req: BodeRequest, amplitude: float, f_hz: float) -> Preset:
    """The run of one (amplitude, frequency), long enough to settle and then hold ``periods``
    periods: the base preset with the sine target about the hand's start (reference), or with the
    target still there and an input sine on the hand (disturbance); no other disturbance."""
    data = to_dict(base)
    values: dict[str, Any] = {"scenario.duration_s": run_length_s(f_hz, req) + base.frame_dt_s}
    data["disturbance"] = []
    if req.input == "reference":
        values.update({
            "scenario.kind": "sine", "scenario.sine.axis": req.axis,
            "scenario.sine.amplitude_px": amplitude, "scenario.sine.frequency_hz": f_hz,
            "scenario.sine.centre_px": list(base.robot.start_px), "scenario.sine.phase_rad": 0.0})
    else:
        sx, sy = base.robot.start_px
        values.update({"scenario.kind": "steps", "scenario.steps.reach_px": 0.0,
                       "scenario.steps.waypoints": [{"t_s": 0.0, "x_px": sx, "y_px": sy}]})
        data["disturbance"] = [disturbance_event(base, req.axis, amplitude, f_hz)]
    if not req.noise:
        values["noise.sigma_px"] = 0.0
    return data_with_values(data, values, "bode")


def disturbance_event(base: Preset, axis: str, amplitude_mm_s: float, f_hz: float
                      ) -> dict[str, Any]:
    """The [[disturbance]] table of the disturbance input: a sine of amplitude_mm_s at f_hz on the
    robot axis that drives image ``axis`` (robot.axis_map), from t = 0 to the run's end."""
    amp = [0.0, 0.0, 0.0]
    amp[AXIS_INDEX[base.robot.axis_map[AXIS_INDEX[axis]]]] = amplitude_mm_s
    return {"kind": "input", "shape": "sine", "t0_s": 0.0, "t1_s": 0.0,
            "amplitude_mm_s": amp, "frequency_hz": f_hz}


def fit_harmonics(t: np.ndarray, x: np.ndarray, f_hz: float, fs_hz: float
                  ) -> tuple[complex, np.ndarray]:
    """Least-squares fit of x(t) = c + sum_k Im(X_k exp(i 2 pi k f t)) over the harmonics k f
    below the Nyquist rate fs/2; returns the fundamental's phasor X_1 and the harmonics' |X_k|
    (k >= 2). The phasor of a sin(w t) + b cos(w t) is a + i b."""
    w = 2.0 * math.pi * f_hz * t
    ks = [k for k in range(1, MAX_HARMONIC + 1) if k * f_hz < 0.5 * fs_hz * (1 - 1e-9)]
    cols = [np.ones_like(t)]
    for k in ks:
        cols += [np.sin(k * w), np.cos(k * w)]
    coef, *_ = np.linalg.lstsq(np.column_stack(cols), x, rcond=None)
    phasors = coef[1::2] + 1j * coef[2::2]
    return complex(phasors[0]), np.abs(phasors[1:])


@dataclass
class Curve:
    """One frequency response: gain (dB re 1 px/px or 1 px/(mm/s)) and phase (deg) per
    frequency (Hz); a measured one has its input's amplitude, in ``unit`` (px or mm_s)."""

    freqs_hz: list[float]
    gain_db: list[float]
    phase_deg: list[float]
    distortion: list[float] = field(default_factory=list)  # harmonics' RMS / fundamental
    amplitude: float | None = None
    status: list[str] = field(default_factory=list)  # each run's end: finished, diverged, ...
    unit: str = "px"

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: a value that could not be measured (a run that diverged) is None; the
        amplitude's key names its unit (amplitude_px, amplitude_mm_s)."""
        out: dict[str, Any] = {"freqs_hz": _json(self.freqs_hz), "gain_db": _json(self.gain_db),
                               "phase_deg": _json(self.phase_deg)}
        if self.amplitude is not None:
            out.update({f"amplitude_{self.unit}": self.amplitude,
                        "distortion": _json(self.distortion), "status": self.status})
        return out


def _json(values: list[float]) -> list[float | None]:
    return [float(v) if math.isfinite(v) else None for v in values]


def measure(base: Preset, req: BodeRequest,
            progress: Callable[[float], bool] | None = None) -> list[Curve]:
    """The measured response at each amplitude (check_request first): one batch of every run.
    ``progress`` as run_batch's (True stops it: the runs not finished then are NaN)."""
    runs = [(a, f) for a in req.amplitudes for f in req.freqs_hz]
    presets = [member(base, req, a, f) for a, f in runs]
    result = run_batch(presets, record=range(len(presets)), progress=progress)
    fs = 1.0 / base.frame_dt_s
    i = AXIS_INDEX[req.axis]
    curves = [Curve([], [], [], [], a, [], UNITS[req.input]) for a in req.amplitudes]
    for n, (a, f) in enumerate(runs):
        curve = curves[req.amplitudes.index(a)]
        rows = result.traces[n].data
        status = result.metrics[n].status
        keep = int(round(req.periods * fs / f))
        curve.freqs_hz.append(f)
        curve.status.append(status)
        if status != RunStatus.FINISHED.word or len(rows) < keep:
            curve.gain_db.append(math.nan)
            curve.phase_deg.append(math.nan)
            curve.distortion.append(math.nan)
            continue
        rows = rows[-keep:]
        t = rows[:, 0]
        if req.input == "reference":
            r1, _ = fit_harmonics(t, rows[:, 5 + i], f, fs)  # p_ref_x / p_ref_y
        else:
            r1 = complex(a)  # the velocity a sin(2 pi f t): its phasor is a
        p1, harm = fit_harmonics(t, rows[:, 1 + i], f, fs)  # p_x / p_y
        g = p1 / r1
        curve.gain_db.append(20.0 * math.log10(abs(g)))
        curve.phase_deg.append(math.degrees(math.atan2(g.imag, g.real)))
        curve.distortion.append(float(np.sqrt(np.sum(harm**2)) / abs(p1)))
    return curves


# -- the LADRC's analytic loop --------------------------------------------------------------------
def _law_frame(preset: Preset, axis: str) -> tuple[np.ndarray, np.ndarray]:
    """One axis's LADRC over one frame as x+ = A x + B (y, r), state x = (z1, z2, u, r_prev):
    the feed-forward v* = (r - r_prev) / frame period when on, then the substeps of
    laws/ladrc.py's equations with y and r held."""
    c = preset.controller.ladrc
    g = getattr(c, axis)
    n = preset.controller.substeps
    fdt = preset.frame_dt_s
    h = fdt / n
    wo, wc, b0 = g.omega_o, g.omega_c, g.b0
    # one substep on the extended state (z1, z2, u | y, r, v*)
    if c.discretisation == "zoh":
        beta = math.exp(-wo * h)
        k1, k2 = 1.0 - beta * beta, (1.0 - beta) ** 2 / h
        # q1 = z1 + h z2 + h b0 u; z1+ = q1 + k1 (y - q1); z2+ = z2 + k2 (y - q1)
        q1 = np.array([1.0, h, h * b0, 0.0, 0.0, 0.0])
        y = np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0])
        z1 = (1.0 - k1) * q1 + k1 * y
        z2 = np.array([0.0, 1.0, 0.0, 0.0, 0.0, 0.0]) + k2 * (y - q1)
    else:
        l1, l2 = 2.0 * wo, wo * wo
        # e = z1 - y; z1+ = z1 + h (z2 + b0 u - l1 e); z2+ = z2 - h l2 e
        z1 = np.array([1.0 - h * l1, h, h * b0, h * l1, 0.0, 0.0])
        z2 = np.array([-h * l2, 1.0, 0.0, h * l2, 0.0, 0.0])
    r, v = np.eye(6)[4], np.eye(6)[5]
    u = (wc * (r - z1) + v - z2) / b0
    sub = np.vstack([z1, z2, u, np.eye(6)[3:]])  # (z1, z2, u, y, r, v*) -> the same, one substep
    step = np.linalg.matrix_power(sub, n)
    # the frame: (z1, z2, u, r_prev | y, r) -> (z1, z2, u, y, r, v*) -> substeps -> new state
    ff = 1.0 / fdt if c.feedforward else 0.0
    into = np.zeros((6, 6))
    into[0, 0] = into[1, 1] = into[2, 2] = into[3, 4] = into[4, 5] = 1.0
    into[5, 5], into[5, 3] = ff, -ff  # v* = (r - r_prev) / fdt
    full = step @ into
    a = np.zeros((4, 4))
    b = np.zeros((4, 2))
    a[:3, :4], b[:3, :] = full[:3, :4], full[:3, 4:]
    b[3, 1] = 1.0  # r_prev+ = r
    return a, b


def _hand_frame(preset: Preset) -> tuple[np.ndarray, np.ndarray]:
    """One robot axis's hand over one frame as (W, v)+ = A (W, v) + B u: steps_per_frame hand
    steps of kernel.hand_advance, v += lag (u - v), W += v dt (the speed limit left out)."""
    dt, tau = preset.sim.dt_s, preset.robot.lag_tau_s
    lag = 1.0 if tau == 0.0 else -math.expm1(-dt / tau)
    one = np.array([[1.0, dt * (1.0 - lag), dt * lag],  # W + dt v+
                    [0.0, 1.0 - lag, lag],
                    [0.0, 0.0, 1.0]])
    frame = np.linalg.matrix_power(one, preset.steps_per_frame)
    return frame[:2, :2], frame[:2, 2:]


def nominal_jacobian(preset: Preset) -> np.ndarray:
    """The true image Jacobian (2x2 px/mm) over the driven robot axes at the hand's start."""
    cam = Camera.from_params(preset.camera)
    w0 = cam.back_project(preset.robot.start_px, preset.robot.start_depth_mm)
    cols = [AXIS_INDEX[a] for a in preset.robot.axis_map]
    return cam.jacobian(w0)[:, cols]


def ladrc_loop(preset: Preset, break_at: str | None = None, input: str = "reference") -> Any:
    """The LADRC's loop as a python-control discrete state-space system (dt = frame period).

    Closed (``break_at`` None): inputs the targets (r_x, r_y) px, or with ``input`` =
    "disturbance" the hand's extra displacements over a frame (w_x, w_y) mm on the robot axes
    that drive image x and y; outputs the image positions (p_x, p_y) px at the frame instants.
    Broken at one axis's plant input (``break_at`` "x" or
    "y", the other axis's loop closed): input the command into the hand, output the law's
    command on that axis, so that the loop transfer is minus it."""
    import control

    if preset.controller.kind != "ladrc":
        raise ValueError("the analytic loop is the LADRC's")
    fdt = preset.frame_dt_s
    laws = []
    for axis in AXES:
        a, b = _law_frame(preset, axis)
        # output u of this frame: the state after the update, u = e3 (A x + B w)
        laws.append(control.ss(a, b, a[2:3, :], b[2:3, :], fdt, inputs=[f"y_{axis}", f"r_{axis}"],
                               outputs=[f"u_{axis}"], name=f"law_{axis}"))
    ha, hb = _hand_frame(preset)
    j = nominal_jacobian(preset)
    # both driven axes' (W, v); p = J W (deviations from the start pose)
    a = np.kron(np.eye(2), ha)
    b = np.hstack([np.kron(np.eye(2), hb), np.kron(np.eye(2), [[1.0], [0.0]])])  # u, then w
    c = np.zeros((2, 4))
    c[:, [0, 2]] = j
    hand = control.ss(a, b, c, np.zeros((2, 4)), fdt, inputs=["g_x", "g_y", "w_x", "w_y"],
                      outputs=["p_x", "p_y"], name="hand")
    d = preset.camera.delay_frames
    if d:  # y_k = p_{k - d}: a shift register per axis
        sa = np.eye(d, k=-1)
        sb = np.eye(d, 1)
        sc = np.eye(1, d, d - 1)
        one = control.ss(sa, sb, sc, np.zeros((1, 1)), fdt)
        delay = control.append(one, one)
    else:
        delay = control.ss(np.zeros((0, 0)), np.zeros((0, 2)), np.zeros((2, 0)), np.eye(2), fdt)
    delay = control.ss(delay.A, delay.B, delay.C, delay.D, fdt, inputs=["p_x", "p_y"],
                       outputs=["y_x", "y_y"], name="delay")
    parts = [*laws, hand, delay]
    if break_at is None:
        conn = [["hand.g_x", "law_x.u_x"], ["hand.g_y", "law_y.u_y"]]
        if input == "reference":
            inplist, names = ["law_x.r_x", "law_y.r_y"], ["r_x", "r_y"]
        else:
            inplist, names = ["hand.w_x", "hand.w_y"], ["w_x", "w_y"]
        return control.interconnect(parts, connections=conn + _common(), inplist=inplist,
                                    outlist=["hand.p_x", "hand.p_y"], inputs=names,
                                    outputs=["p_x", "p_y"], check_unused=False)
    other = "y" if break_at == "x" else "x"
    conn = [[f"hand.g_{other}", f"law_{other}.u_{other}"]]
    return control.interconnect(parts, connections=conn + _common(),
                                inplist=[f"hand.g_{break_at}"],
                                outlist=[f"law_{break_at}.u_{break_at}"],
                                inputs=[f"g_{break_at}"], outputs=[f"u_{break_at}"],
                                check_unused=False)  # the targets are inputs of no interest


def _common() -> list[list[str]]:
    return [["delay.p_x", "hand.p_x"], ["delay.p_y", "hand.p_y"],
            ["law_x.y_x", "delay.y_x"], ["law_y.y_y", "delay.y_y"]]


def analytic_curve(preset: Preset, axis: str, freqs_hz: list[float] | tuple[float, ...],
                   input: str = "reference") -> Curve:
    """The analytic closed loop's response on ``axis``: from the target to the image position
    (px/px), or from a velocity sine on the hand (the disturbance input) to it (px per mm/s).

    A velocity d(t) = Im(D e^(i w t)) moves the hand by sum_j dt d(t_k + j dt) over frame k (the
    kernel's hand steps, each from its own time), that is Im(D G e^(i w t_k)) with
    G = dt sum_j e^(i w j dt): the loop's response to the per-frame displacement, times G."""
    sys = ladrc_loop(preset, input=input)
    i = AXIS_INDEX[axis]
    w = 2.0 * math.pi * np.asarray(freqs_hz, dtype=float)
    z = np.exp(1j * w * preset.frame_dt_s)
    g = np.array([sys(zk)[i, i] for zk in z])
    if input == "disturbance":
        dt = preset.sim.dt_s
        j = np.arange(preset.steps_per_frame)
        g = g * dt * np.exp(1j * np.outer(w, j) * dt).sum(axis=1)
    return Curve(list(map(float, freqs_hz)), list(20.0 * np.log10(np.abs(g))),
                 list(np.degrees(np.angle(g))))


def ladrc_margins(preset: Preset, axis: str) -> dict[str, Any]:
    """Margins of the analytic loop broken at ``axis``'s plant input (the other loop closed):
    the gain margin (dB, how much the loop gain may grow; None: no phase crossover above 1,
    it may grow without bound as far as this model knows) and the phase margin (deg), with
    their crossover frequencies (Hz). A crossover where the gain is below 1 is left out: the
    plant's and the observer's integrators hold the phase near -180 deg at low frequency, where
    such a crossover is numerically arbitrary."""
    import control

    loop = -ladrc_loop(preset, break_at=axis)
    with warnings.catch_warnings():  # python-control says when it falls back to its frd method
        warnings.simplefilter("ignore", UserWarning)
        gms, pms, _, wpcs, wgcs, _ = control.stability_margins(loop, returnall=True)
    hz = 1.0 / (2.0 * math.pi)
    up = [(g, w) for g, w in zip(gms, wpcs) if math.isfinite(g) and g > 1.0]
    pm = [(p, w) for p, w in zip(pms, wgcs) if math.isfinite(p)]
    gm = min(up, default=None)
    phase = min(pm, key=lambda v: abs(v[0]), default=None)
    stable = bool(np.all(np.abs(ladrc_loop(preset).poles()) < 1.0))
    return {"closed_loop_stable": stable,  # margins of an unstable loop mean nothing
            "gain_margin_db": None if gm is None else 20.0 * math.log10(gm[0]),
            "phase_crossover_hz": None if gm is None else float(gm[1] * hz),
            "phase_margin_deg": None if phase is None else float(phase[0]),
            "gain_crossover_hz": None if phase is None else float(phase[1] * hz)}


def closed_loop_poles(preset: Preset) -> np.ndarray:
    """The analytic loop's poles as continuous-time equivalents ln(z) / frame period (1/s);
    the loop is stable when every |z| < 1 (real part < 0)."""
    z = ladrc_loop(preset).poles()
    z = z[np.abs(z) > 1e-12]  # the poles at 0 (u and a delay line's are not states of the loop)
    return np.log(z.astype(complex)) / preset.frame_dt_s


def gaps(measured: Curve, analytic: Curve) -> tuple[float, float]:
    """The worst gain gap (dB) and phase gap (deg, wrapped to +-180) between two curves over
    their common frequencies (NaN ignored)."""
    g = np.abs(np.asarray(measured.gain_db) - np.asarray(analytic.gain_db))
    p = np.asarray(measured.phase_deg) - np.asarray(analytic.phase_deg)
    p = np.abs((p + 180.0) % 360.0 - 180.0)
    return float(np.nanmax(g)), float(np.nanmax(p))


@dataclass
class BodeResult:
    """The measured curves (one per amplitude), the analytic curve and margins where a model
    exists (LADRC), and the worst gaps between the smallest amplitude's curve and the model."""

    request: BodeRequest
    measured: list[Curve]
    analytic: Curve | None = None
    margins: dict[str, Any] | None = None
    max_gain_gap_db: float | None = None
    max_phase_gap_deg: float | None = None
    analytic_fine: Curve | None = None  # the analytic curve on a fine grid, for drawing

    def to_dict(self) -> dict[str, Any]:
        r = self.request
        out: dict[str, Any] = {"input": r.input, "axis": r.axis, "gain_unit": GAIN_UNITS[r.input],
                               "settle_s": r.settle_s,
                               "periods": r.periods, "noise": r.noise,
                               "measured": [c.to_dict() for c in self.measured]}
        if self.analytic is not None:
            out["analytic"] = self.analytic.to_dict()
            out["margins"] = self.margins
            out["max_gain_gap_db"] = self.max_gain_gap_db
            out["max_phase_gap_deg"] = self.max_phase_gap_deg
        return out


def bode(base: Preset, req: BodeRequest, source: str = "<preset>") -> BodeResult:
    """check_request, measure, and (LADRC) the analytic curve, margins and gaps."""
    check_request(base, req, source)
    measured = measure(base, req)
    result = BodeResult(req, measured)
    if base.controller.kind == "ladrc":
        result.analytic = analytic_curve(base, req.axis, req.freqs_hz, req.input)
        fine = np.geomspace(min(req.freqs_hz), max(req.freqs_hz), 200)
        result.analytic_fine = analytic_curve(base, req.axis, fine, req.input)
        result.margins = ladrc_margins(base, req.axis)
        smallest = measured[int(np.argmin(req.amplitudes))]
        result.max_gain_gap_db, result.max_phase_gap_deg = gaps(smallest, result.analytic)
    return result


# -- the ADRC: the describing function of fal() and the chatter it predicts ----------------------
def fal(e: np.ndarray, alpha: float, delta: float) -> np.ndarray:
    """Han's fal (laws/adrc.py) on an array: |e|^α sign(e) outside ±δ, e δ^(α-1)
    inside."""
    e = np.asarray(e, dtype=float)
    return np.where(np.abs(e) > delta, np.sign(e) * np.abs(e) ** alpha, e * delta ** (alpha - 1.0))


def fal_describing_function(amplitude: float, alpha: float, delta: float, n: int = 4096) -> float:
    """N(A) of fal: the fundamental of fal(A sin θ) over A (fal is odd and memoryless, so N is
    real), by the midpoint rule over one period; A -> 0 gives the linear-zone slope δ^(α-1)."""
    theta = (np.arange(n) + 0.5) * (2.0 * math.pi / n)
    s = np.sin(theta)
    return float(2.0 * np.mean(fal(amplitude * s, alpha, delta) * s) / amplitude)


def _adrc_quasi_linear(preset: Preset, axis: str, n_eso: tuple[float, float]) -> np.ndarray:
    """One axis's ADRC loop over one frame with the ESO's two fal() replaced by the gains n_eso
    (their describing functions at the ESO error's amplitude) and the NLSEF's by its linear-zone
    slope (its input, z1 - z2, stays inside ±δ when the oscillation is small); the TD is outside
    the loop (it sees the target only). State (z2, z3, u, the hand's W and v on this axis, the
    delay line), the plant the diagonal entry of the true Jacobian at the start pose."""
    g = getattr(preset.controller, axis)
    i = AXIS_INDEX[axis]
    j = nominal_jacobian(preset)[i, i]
    n = preset.controller.substeps
    h = preset.frame_dt_s / n
    n1, n2 = n_eso
    slope = g.delta ** (g.alpha - 1.0)
    # substep on (z2, z3, u | y): e = z2 - y; z2+ = z2 + h (z3 - b1 N1 e + Ĵ u);
    # z3+ = z3 - h b2 N2 e; u+ = -k0 s z2+ - z3+ / Ĵ
    z2 = np.array([1.0 - h * g.b1 * n1, h, h * g.j_hat, h * g.b1 * n1])
    z3 = np.array([-h * g.b2 * n2, 1.0, 0.0, h * g.b2 * n2])
    u = -g.k0 * slope * z2 - z3 / g.j_hat
    sub = np.vstack([z2, z3, u, np.eye(4)[3]])
    law = np.linalg.matrix_power(sub, n)  # (z2, z3, u, y) -> (z2, z3, u, y)
    ha, hb = _hand_frame(preset)
    d = preset.camera.delay_frames
    size = 3 + 2 + d
    m = np.zeros((size, size))
    # y of this frame: p = j W (d = 0) or the oldest delay slot
    y_of = np.zeros(size)
    if d:
        y_of[5 + d - 1] = 1.0
    else:
        y_of[3] = j
    ctl = law[:3, :3] @ np.eye(3, size) + np.outer(law[:3, 3], y_of)  # new (z2, z3, u)
    m[:3] = ctl
    m[3:5] = ha @ np.eye(2, size, 3) + np.outer(hb[:, 0], ctl[2])  # the hand holds the new u
    if d:
        m[5] = np.eye(size)[3] * j  # the delay line takes this frame's p = j W
        for k in range(1, d):
            m[5 + k] = np.eye(size)[5 + k - 1]
    return m


def adrc_chatter_prediction(preset: Preset, axis: str = "x",
                            amplitudes: np.ndarray | None = None) -> dict[str, Any]:
    """Harmonic balance of the ADRC's ESO fal() on one axis: over a grid of amplitudes A (px) of
    the ESO error z2 - y, the spectral radius of the quasi-linear loop. A predicted limit cycle is
    an A where it crosses 1 (stable when the loop is unstable below A and stable above): its
    frequency is the angle of the critical pole over the frame period, and the command's
    amplitude that mode's u over its ESO error times A; its chatter (total variation of u per
    second, metrics.py) is then 4 |u| f. Returns the grid, the radii and the crossings."""
    g = getattr(preset.controller, axis)
    amps = np.geomspace(1e-4, 1e3, 141) if amplitudes is None else np.asarray(amplitudes)
    radii, cycles = [], []
    prev = None
    for a in amps:
        nd = (fal_describing_function(a, g.alpha1, g.delta1),
              fal_describing_function(a, g.alpha2, g.delta2))
        m = _adrc_quasi_linear(preset, axis, nd)
        w, v = np.linalg.eig(m)
        k = int(np.argmax(np.abs(w)))
        rho = float(abs(w[k]))
        radii.append(rho)
        if prev is not None and (prev - 1.0) * (rho - 1.0) < 0.0:
            i = AXIS_INDEX[axis]
            j = nominal_jacobian(preset)[i, i]
            d = preset.camera.delay_frames
            vec = v[:, k]
            y = vec[5 + d - 1] if d else j * vec[3]
            e = vec[0] - y
            f_hz = abs(float(np.angle(w[k]))) / (2.0 * math.pi * preset.frame_dt_s)
            u_amp = float(abs(vec[2] / e) * a) if abs(e) > 0 else math.nan
            cycles.append({"amplitude_px": float(a), "frequency_hz": f_hz,
                           "stable": bool(prev > 1.0 > rho), "u_amplitude_mm_s": u_amp,
                           "chatter_mm_s2": 4.0 * u_amp * f_hz})
        prev = rho
    return {"amplitudes_px": amps.tolist(), "spectral_radius": radii, "limit_cycles": cycles,
            "small_signal_radius": radii[0], "large_signal_radius": radii[-1]}


# -- the observer's and the law's bandwidths, beside the gains ------------------------------------
#: The error amplitude (px) at which the ADRC's equivalent bandwidths are stated by default.
BANDWIDTH_AMPLITUDE_PX = 1.0


def bandwidths(preset: Preset, amplitude_px: float = BANDWIDTH_AMPLITUDE_PX
               ) -> dict[str, dict[str, Any]] | None:
    """Per image axis, the observer's and the controller's bandwidths (rad/s), None for a law
    without an observer (ibvs, broyden).

    LADRC: its gains ω_o and ω_c themselves, and ω_o h (h the substep: the euler observer goes
    unstable near 0.82, docs/analysis.md). ADRC: their equivalents at an error amplitude A (px)
    from the describing function N(A) of each fal() (the fundamental of fal(A sin θ) over A):
    the ESO linearised, s² + b1 N1 s + b2 N2, gives ω_o = sqrt(b2 N2) and its damping
    ζ_o = b1 N1 / (2 ω_o) (the LADRC's ESO is b1 = 2 ω_o, b2 = ω_o², ζ_o = 1); the NLSEF on the
    plant y' = Ĵ u, u = k0 fal(e), gives ω_c = |Ĵ| k0 N(A). Below δ the N(A) are fal's linear-zone
    slopes δ^(α-1), so small errors see the largest bandwidths."""
    kind = preset.controller.kind
    h = preset.frame_dt_s / preset.controller.substeps
    out: dict[str, dict[str, Any]] = {}
    if kind == "ladrc":
        for axis in AXES:
            g = getattr(preset.controller.ladrc, axis)
            out[axis] = {"omega_o_rad_s": g.omega_o, "omega_c_rad_s": g.omega_c,
                         "zeta_o": 1.0, "omega_o_h": g.omega_o * h,
                         "basis": "the LADRC's gains"}
        return out
    if kind != "adrc":
        return None
    if not (math.isfinite(amplitude_px) and amplitude_px > 0):
        raise ValueError(f"amplitude_px must be > 0 (got {amplitude_px})")
    for axis in AXES:
        g = getattr(preset.controller, axis)
        n1 = fal_describing_function(amplitude_px, g.alpha1, g.delta1)
        n2 = fal_describing_function(amplitude_px, g.alpha2, g.delta2)
        n0 = fal_describing_function(amplitude_px, g.alpha, g.delta)
        wo = math.sqrt(g.b2 * n2)
        out[axis] = {"omega_o_rad_s": wo, "omega_c_rad_s": abs(g.j_hat) * g.k0 * n0,
                     "zeta_o": g.b1 * n1 / (2.0 * wo), "omega_o_h": wo * h,
                     "amplitude_px": amplitude_px,
                     "basis": f"describing function of fal() at |e| = {amplitude_px:g} px"}
    return out
