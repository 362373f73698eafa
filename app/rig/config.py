"""What a preset needs to run a rig, derived when it can be and one line when it cannot.

A rig runs at a camera's frame rate. A preset whose camera takes an image every simulation step
(``camera.frame_period_s = 0``, as the paper's simulation does) gets a frame period of
:data:`FRAME_S` (rounded to a whole number of sim.dt_s) and the substeps that keep its law's
step (frame / law step, at most ``controller.substeps``' maximum); a frame period given with
``--set`` but no substeps gets the substeps that keep the preset's law step too. What was chosen
is said in the rig's first lines.

Refused, in one line naming every key to change (all the problems at once): a frame period under
loop.MIN_PERIOD_S; a law step no substeps can keep; a speed limit above the arm's own limit
(rig.speed_limit_mm_s over robot.speed_limit_mm_s); a command expiry shorter than two frames
(the arm would stop between good frames); a simulated hand that starts
outside the workspace box (Arm would be refused forever).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from handeye_core.camera import Camera
from handeye_core.params import ControllerParams, Preset
from handeye_core.presets import preset_from_dict, to_dict

from app.rig.loop import MIN_PERIOD_S

FRAME_S = 0.04  # a camera's usual 25 Hz
MAX_SUBSTEPS = next(int(m.le) for m in ControllerParams.model_fields["substeps"].metadata
                    if getattr(m, "le", None) is not None)  # the model's own bound


class RigConfigError(ValueError):
    """A preset or rig flag that cannot run: one line naming the keys (or flags) to change."""


def law_step_s(preset: Preset) -> float:
    """The law's integration step: the frame period over the substeps, s."""
    return preset.frame_dt_s / preset.controller.substeps


def _ms(seconds: float) -> str:
    return f"{1000 * seconds:.3g} ms"


def _with(preset: Preset, changes: dict[str, Any]) -> Preset:
    return preset_from_dict(to_dict(preset), "<rig>", changes)


def _frame_for(dt: float, law_h: float, target: float = FRAME_S) -> tuple[float, int] | None:
    """(frame period, substeps) near ``target`` that is whole in sim.dt_s and in the law step."""
    per_dt = law_h / dt  # law steps per sim step (1/substeps of the preset at frame = dt)
    k = max(1, round(target / dt))
    while k * dt >= MIN_PERIOD_S - 1e-12:
        n = k / per_dt
        if abs(n - round(n)) < 1e-6 and 1 <= round(n) <= MAX_SUBSTEPS:
            return k * dt, int(round(n))
        k -= 1
    return None


def rig_preset(preset: Preset, base: Preset | None = None, given: set[str] = frozenset(),
               robot: str = "sim") -> tuple[Preset, list[str]]:
    """(the preset the rig runs, lines saying what was chosen); RigConfigError if it cannot run.

    ``base``: the preset before the command's --set overrides, whose law step a frame period
    given alone keeps; ``given``: the keys set by --set (never changed here).
    """
    notes: list[str] = []
    problems: list[str] = []
    base = base or preset
    law_h = law_step_s(base)
    period = preset.camera.frame_period_s
    frame_given = "camera.frame_period_s" in given
    subs_given = "controller.substeps" in given
    if period == 0.0 or (frame_given and not subs_given):
        target = FRAME_S if period == 0.0 else period
        found = _frame_for(preset.sim.dt_s, law_h, target)
        if period != 0.0 and found is not None and abs(found[0] - period) > 1e-12:
            found = None  # the user's frame period stays as given
        if found is None:
            if period == 0.0:
                problems.append(f"camera.frame_period_s is 0 (an image every sim.dt_s) and no "
                                f"frame period near {_ms(FRAME_S)} keeps the law's "
                                f"{_ms(law_h)} step with at most {MAX_SUBSTEPS} substeps: set "
                                f"camera.frame_period_s and controller.substeps")
        else:
            frame, substeps = found
            changes: dict[str, Any] = {"controller.substeps": substeps}
            if period == 0.0:
                changes["camera.frame_period_s"] = frame
                notes.append(f"camera.frame_period_s is 0 in this preset (an image every sim "
                             f"step): the rig uses camera.frame_period_s = {frame:g} s and "
                             f"controller.substeps = {substeps}, which keep the law's "
                             f"{_ms(law_h)} step (--set them to choose others)")
            elif substeps != preset.controller.substeps:
                notes.append(f"camera.frame_period_s = {frame:g} s: controller.substeps = "
                             f"{substeps} keeps the preset's {_ms(law_h)} law step (--set "
                             f"controller.substeps to choose another)")
            preset = _with(preset, changes)
    if 0.0 < preset.frame_dt_s < MIN_PERIOD_S:
        h = law_step_s(preset) if subs_given else law_h
        hint = _frame_for(preset.sim.dt_s, h)
        keep = (f"set camera.frame_period_s={hint[0]:g} and controller.substeps={hint[1]} (they "
                f"keep the law's {_ms(h)} step)" if hint else
                "set camera.frame_period_s and controller.substeps")
        problems.append(f"camera.frame_period_s = {preset.frame_dt_s:g} s is faster than the "
                        f"rig's {_ms(MIN_PERIOD_S)} floor: {keep}")
    r = preset.rig
    if 0.0 < preset.robot.speed_limit_mm_s < r.speed_limit_mm_s:
        problems.append(f"rig.speed_limit_mm_s = {r.speed_limit_mm_s:g} mm/s is above the "
                        f"arm's robot.speed_limit_mm_s = {preset.robot.speed_limit_mm_s:g} mm/s: "
                        f"set rig.speed_limit_mm_s to {preset.robot.speed_limit_mm_s:g} or less")
    need = 2 * preset.frame_dt_s  # one late frame does not let the arm stall
    if r.command_expiry_s < need:
        problems.append(f"rig.command_expiry_s = {r.command_expiry_s:g} s is shorter than two "
                        f"frames ({need:g} s): the arm would stop between good frames; set "
                        f"rig.command_expiry_s to {need:g} or more, or lower "
                        f"camera.frame_period_s")
    if robot in ("sim", "mujoco"):
        cam = Camera.from_params(preset.camera)
        start = cam.back_project(preset.robot.start_px, preset.robot.start_depth_mm)
        lo, hi = np.asarray(r.workspace_min_mm), np.asarray(r.workspace_max_mm)
        if not ((lo <= start) & (start <= hi)).all():
            problems.append(f"the simulated hand starts at {np.round(start, 1).tolist()} mm, "
                            f"outside the workspace box: widen rig.workspace_min_mm / "
                            f"rig.workspace_max_mm or move robot.start_px / "
                            f"robot.start_depth_mm")
    if problems:
        raise RigConfigError("; ".join(problems))
    notes.append(f"frame {_ms(preset.frame_dt_s)} ({1 / preset.frame_dt_s:.3g} Hz), law step "
                 f"{_ms(law_step_s(preset))} ({preset.controller.substeps} substeps); speed "
                 f"limit {r.speed_limit_mm_s:g} mm/s; workspace {list(r.workspace_min_mm)} .. "
                 f"{list(r.workspace_max_mm)} mm; commands expire after "
                 f"{_ms(r.command_expiry_s)}; watchdog at frame + {_ms(r.deadline_margin_s)}")
    return preset, notes
