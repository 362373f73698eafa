"""Size limits of command-line jobs: the core's limits (handeye_core/limits.py) as flags' defaults.

A run, sweep, study, tune, report or replay too large is refused before it starts, with its size,
an estimated time and the flag that allows it; the counting lives in the core beside each job.
Image mode's camera frames are weighted by their render and detection in the core's rule
(handeye_core.limits.weighted_steps, the dashboard's too), so --max-steps bounds its time too.
"""

from __future__ import annotations

from collections.abc import Sequence

from handeye_core.limits import (BATCH_STEPS_PER_S, MAX_JOB_STEPS, MAX_RECORDED_STEPS,
                                 MAX_RUN_STEPS, MAX_SWEEP_RUNS, SINGLE_STEPS_PER_S, check_steps,
                                 human_time, image_frame_steps, run_steps, size_label,
                                 weighted_steps)
from handeye_core.params import Preset
from handeye_core.presets import PresetError
from handeye_core.sweep import GridAxis
from handeye_core.sweep import sweep_steps as _core_sweep_steps

from app.cli.args import UsageError
from app.cli.problems import cli_lines

#: Default --max-steps of `sweep`, over all its runs (the core's job limit).
MAX_SWEEP_STEPS = MAX_JOB_STEPS

def sweep_steps(base: Preset, axes: Sequence[GridAxis], n_seeds: int) -> int:
    """Integration steps of a whole sweep, counted without building the grid (the core's)."""
    return _core_sweep_steps(base, axes, n_seeds)


def check_size(what: str, steps: int, limit: int, steps_per_s: float) -> None:
    """Refuse a job of more than ``limit`` steps (UsageError: one line, exit 2)."""
    try:
        check_steps(what, steps, limit, steps_per_s)
    except PresetError as exc:
        raise UsageError(cli_lines(exc)) from None


__all__ = ["BATCH_STEPS_PER_S", "image_frame_steps", "MAX_JOB_STEPS", "MAX_RECORDED_STEPS",
           "MAX_RUN_STEPS", "MAX_SWEEP_RUNS", "MAX_SWEEP_STEPS", "SINGLE_STEPS_PER_S", "check_size",
           "human_time", "run_steps", "size_label", "sweep_steps", "weighted_steps"]
