"""The closed loop: camera, noise, delay, two ADRCs and the hand, stepped one camera frame at a time.

``Simulation(preset)`` is ready at t = 0; ``step()`` advances one controller step (one camera
frame) and returns its trace row; ``run()`` steps to the end and returns the trace and metrics.
``set_params(preset)`` swaps in new parameters between two steps and keeps the state: this is
what live tuning uses.

One step at time t_k, in this order:
1. the camera sees the hand: p_k = g(W(t_k)); the measurement pm_k = p_k + noise_k goes into the
   delay line and the controller is given pm_{k - delay} (pm_0 until the line is full);
2. the target p*_k = p*(t_k); at k = 0 both ADRCs start at rest on the first measurement;
3. both ADRCs update (``controller.substeps`` Euler substeps over the frame, see adrc.py), or
   the baseline controller.kind names (baselines.py: ibvs, broyden, ladrc; it also sees the hand
   position W(t_k), and its trace columns z1..z3 hold its own states, see baselines.py);
4. the row is recorded; a non-finite or out-of-bound value stops the run as diverged, and a step
   task whose last target is reached (|pm - p*| < reach_px) stops as reached;
5. the hand integrates the held command over the frame: ``steps_per_frame`` steps of sim.dt_s.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from .adrc import AdrcAxis
from .baselines import make_baseline
from .camera import Camera
from .metrics import Metrics, compute_metrics
from .noise import NoiseSource
from .params import Preset
from .plant import Plant
from .scenarios import Scenario, make_scenario
from .trace import Trace

RUNNING, FINISHED, REACHED, DIVERGED = "running", "finished", "reached", "diverged"


@dataclass(frozen=True)
class RunResult:
    """A finished run: its trace and metrics."""

    trace: Trace
    metrics: Metrics


class Simulation:
    """One closed-loop run of a preset; deterministic for a given preset (and its seed)."""

    def __init__(self, preset: Preset, record: bool = True):
        self.record = record
        self.preset = preset
        self.reset()

    # -- set-up -----------------------------------------------------------------------------------
    def reset(self, preset: Preset | None = None) -> None:
        """Start again at t = 0 (with a new preset if given): new noise, hand at its start."""
        if preset is not None:
            self.preset = preset
        p = self.preset
        self.camera = Camera.from_params(p.camera)
        self.scenario: Scenario = make_scenario(p.scenario)
        self.noise = NoiseSource(p.noise.seed, p.noise.sigma_px, p.noise.clip_px)
        start = self.camera.back_project(p.robot.start_px, p.robot.start_depth_mm)
        self.plant = Plant(p.robot, p.arm, p.sim.dt_s, start)
        self.ctrl_x = AdrcAxis(p.controller.x)
        self.ctrl_y = AdrcAxis(p.controller.y)
        self.baseline = make_baseline(p, self.camera)  # None: the ADRC runs
        self._fresh = True  # the controller starts at rest on the next measurement
        self.t = 0.0
        self.frame = 0
        self.status = RUNNING
        self.event_t: float | None = None  # time of reach or divergence
        self.reason = ""
        self.rows: list[tuple[float, ...]] = []
        self.last_row: tuple[float, ...] | None = None
        self._delay: deque[tuple[float, float]] = deque()
        self._t0, self._k = 0.0, 0  # t = _t0 + _k * frame_dt, exact between parameter changes
        self._apply(p)

    def set_params(self, preset: Preset) -> None:
        """Use new parameters from the next step on, continuing from the current state.

        Everything applies live except what only defines a start: the noise seed, the hand's start
        and the scenario kind take effect at the next reset().
        """
        self.preset = preset
        self.camera = Camera.from_params(preset.camera)
        if preset.scenario.kind == self._scenario_kind:
            self.scenario = make_scenario(preset.scenario)
        self.noise.set_level(preset.noise.sigma_px, preset.noise.clip_px)
        self.plant.set_params(preset.robot, preset.arm, preset.sim.dt_s)
        self.ctrl_x.set_gains(preset.controller.x)
        self.ctrl_y.set_gains(preset.controller.y)
        if preset.controller.kind != self._controller_kind:
            # A new law starts at rest on the next measurement.
            self.baseline = make_baseline(preset, self.camera)
            self._fresh = True
        elif self.baseline is not None:
            self.baseline.set_params(preset, self.camera)
        self._apply(preset)

    def _apply(self, p: Preset) -> None:
        """Cache the per-step constants as plain floats (the step is the hot loop)."""
        self._scenario_kind = p.scenario.kind
        self._controller_kind = p.controller.kind
        frame_dt = p.frame_dt_s
        if self.frame > 0 and frame_dt != getattr(self, "frame_dt", frame_dt):
            self._t0, self._k = self.t, 0
        self.frame_dt = frame_dt
        self.steps_per_frame = p.steps_per_frame
        self.substeps = p.controller.substeps
        self.h = frame_dt / p.controller.substeps
        if p.camera.delay_frames != getattr(self, "delay", 0):
            # The line only holds frames while a delay is on: refill it from the next frame
            # rather than hand the controller a frame left over from an earlier setting.
            self._delay.clear()
        self.delay = p.camera.delay_frames
        cam = self.camera
        self._cam = (*cam.R.ravel().tolist(), *cam.t.tolist(), cam.fx, cam.fy)
        self.duration = p.scenario.duration_s
        self._bound_px, self._bound_u = p.sim.diverge_px, p.sim.diverge_mm_s
        steps = p.scenario.steps
        self._reach = steps.reach_px if p.scenario.kind == "steps" else 0.0

    # -- stepping ---------------------------------------------------------------------------------
    def step(self) -> tuple[float, ...] | None:
        """Advance one camera frame; return its trace row, or None once the run has ended."""
        if self.status != RUNNING:
            return None
        t = self.t
        r00, r01, r02, r10, r11, r12, r20, r21, r22, t0, t1, t2, fx, fy = self._cam
        wx, wy, wz = self.plant.W
        zc = r20 * wx + r21 * wy + r22 * wz + t2
        if not zc > 1e-6:
            return self._stop_diverged(t, "the hand is not in front of the camera")
        px = fx * (r00 * wx + r01 * wy + r02 * wz + t0) / zc
        py = fy * (r10 * wx + r11 * wy + r12 * wz + t1) / zc
        nx, ny = self.noise.next()
        if self.delay:
            self._delay.append((px + nx, py + ny))
            if len(self._delay) > self.delay + 1:
                self._delay.popleft()
            mx, my = self._delay[0]
        else:
            mx, my = px + nx, py + ny
        rx, ry = self.scenario.target(t)
        if self.baseline is None:
            cx, cy = self.ctrl_x, self.ctrl_y
            if self._fresh:
                cx.reset(mx)
                cy.reset(my)
                self._fresh = False
            ux = cx.update(rx, mx, self.h, self.substeps)
            uy = cy.update(ry, my, self.h, self.substeps)
            row = (t, px, py, mx, my, rx, ry, ux, uy, wx, wy, wz,
                   cx.z1, cx.z2, cx.z3, cy.z1, cy.z2, cy.z3)
        else:
            bl = self.baseline
            if self._fresh:
                bl.reset(mx, my, rx, ry, wx, wy, wz)
                self._fresh = False
            ux, uy = bl.update(rx, ry, mx, my, wx, wy, wz)
            row = (t, px, py, mx, my, rx, ry, ux, uy, wx, wy, wz, *bl.states())
        if self.record:
            self.rows.append(row)
        self.last_row = row
        self.frame += 1
        b, bu = self._bound_px, self._bound_u
        if not (-b < px < b and -b < py < b and -b < px - rx < b and -b < py - ry < b
                and -bu < ux < bu and -bu < uy < bu):
            return self._stop_diverged(t, "the image position, its error or the command left the "
                                       f"sane bound (|p| < {b:g} px, |u| < {bu:g} mm/s)", row)
        if self._reach > 0.0 and math.hypot(mx - rx, my - ry) < self._reach \
                and self.scenario.is_final(t):
            self.status, self.event_t = REACHED, t
            return row
        self.plant.advance(ux, uy, self.steps_per_frame)
        self._k += 1
        self.t = self._t0 + self._k * self.frame_dt
        if self.t >= self.duration - 1e-9:
            self.status = FINISHED
        return row

    def _stop_diverged(self, t: float, reason: str,
                       row: tuple[float, ...] | None = None) -> tuple[float, ...] | None:
        self.status, self.event_t, self.reason = DIVERGED, t, reason
        return row

    def run(self, duration_s: float | None = None) -> RunResult:
        """Step until the run ends (or duration_s of simulated time more); return trace and metrics."""
        end = self.duration if duration_s is None else self.t + duration_s
        step = self.step
        while self.status == RUNNING and self.t < end - 1e-9:
            step()
        return RunResult(self.trace(), self.metrics())

    # -- results ----------------------------------------------------------------------------------
    def trace(self) -> Trace:
        """The recorded trace so far."""
        return Trace.from_rows(self.rows)

    def metrics(self) -> Metrics:
        """Metrics of the recorded trace so far."""
        return compute_metrics(self.trace(), self.preset.metrics, self.status, self.event_t,
                               self.reason, end_t=self.t)

    @property
    def hand_mm(self) -> np.ndarray:
        """Current hand position in the world, mm."""
        return np.array(self.plant.W)


def simulate(preset: Preset) -> RunResult:
    """Run a preset from start to end."""
    return Simulation(preset).run()
