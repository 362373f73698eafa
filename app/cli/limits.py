"""Size limits of command-line jobs: the core's limits (handeye_core/limits.py) as flags' defaults.

A run, sweep, study, tune, report or replay too large is refused before it starts, with its size,
an estimated time and the flag that allows it; the counting lives in the core beside each job.
"""

from __future__ import annotations

from handeye_core.limits import (BATCH_STEPS_PER_S, MAX_JOB_STEPS, MAX_RECORDED_STEPS,
                                 MAX_RUN_STEPS, MAX_SWEEP_RUNS, SINGLE_STEPS_PER_S, check_steps,
                                 human_time, run_steps)
from handeye_core.presets import PresetError

from app.cli.args import UsageError

#: Default --max-steps of `sweep`, over all its runs (the core's job limit).
MAX_SWEEP_STEPS = MAX_JOB_STEPS


def check_size(what: str, steps: int, limit: int, steps_per_s: float) -> None:
    """Refuse a job of more than ``limit`` steps (UsageError: one line, exit 2)."""
    try:
        check_steps(what, steps, limit, steps_per_s)
    except PresetError as exc:
        raise UsageError(exc.problems) from None


__all__ = ["BATCH_STEPS_PER_S", "MAX_JOB_STEPS", "MAX_RECORDED_STEPS", "MAX_RUN_STEPS",
           "MAX_SWEEP_RUNS", "MAX_SWEEP_STEPS", "SINGLE_STEPS_PER_S", "check_size", "human_time",
           "run_steps"]
