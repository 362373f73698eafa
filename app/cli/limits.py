"""Size limits of command-line jobs: a run, sweep or tune too large is refused before it starts.

A job's size is counted in integration steps of ``sim.dt_s`` (``scenario.duration_s / sim.dt_s``
per run, summed over a sweep's runs). Past ``--max-steps`` the job is refused with its step count,
an estimated time and the flag that allows it. The defaults leave room for anything a user means
to run: the model's longest run (36 000 s) at the default 1 ms step is 3.6e7 steps, and a sweep
of 10 000 runs of 60 s is 6e8.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from handeye_core.params import Preset
from handeye_core.sweep import SEED_KEY, GridAxis

from app.cli.args import UsageError

#: Default --max-steps of `run` (and of one tuning evaluation): 1e8 steps.
MAX_RUN_STEPS = 100_000_000
#: Default --max-steps of `sweep`, over all its runs: 1e10 steps.
MAX_SWEEP_STEPS = 10_000_000_000

#: Rough speeds on this 2-core machine, for the estimate in a refusal only (integration steps
#: per second), from the compiled kernel's figures in the README's Speed section measured under
#: load (benchmarks/bench_kernel.py): a single run at about 1.5 us per step, a batch at about
#: 1.2 us per run-step. Update them with the benchmark when the engine changes.
SINGLE_STEPS_PER_S = 6.0e5
BATCH_STEPS_PER_S = 8.0e5

#: Image mode (camera.measure = "image") renders and detects every camera frame in Python: a frame
#: costs about 0.5-0.8 ms under load (benchmarks/bench_image_mode.py), as much as this many
#: kernel steps; its frames are counted so in a job's size, so --max-steps bounds its time too.
IMAGE_FRAME_STEPS = 500

DURATION_KEY, DT_KEY = "scenario.duration_s", "sim.dt_s"


def weighted_steps(preset: Preset, steps: int) -> int:
    """A job's size in steps, an image-mode frame counting IMAGE_FRAME_STEPS steps."""
    if preset.camera.measure != "image":
        return steps
    return steps + math.ceil(steps / preset.steps_per_frame) * IMAGE_FRAME_STEPS


def size_label(what: str, preset: Preset) -> str:
    """The job's name in a refusal, saying when its frames are rendered (image mode)."""
    if preset.camera.measure != "image":
        return what
    return f"{what} (image mode: each camera frame counts {IMAGE_FRAME_STEPS} steps)"


def run_steps(duration_s: float, dt_s: float) -> int:
    """Integration steps of one run."""
    return max(1, math.ceil(duration_s / dt_s - 1e-9))


def sweep_steps(base: Preset, axes: Sequence[GridAxis], n_seeds: int) -> int:
    """Integration steps of a whole sweep (exact over duration and dt axes, if any)."""
    durations = [base.scenario.duration_s]
    dts = [base.sim.dt_s]
    others = 1 if any(a.key == SEED_KEY for a in axes) else n_seeds
    for a in axes:
        if a.key == DURATION_KEY:
            durations = list(a.values)
        elif a.key == DT_KEY:
            dts = list(a.values)
        else:
            others *= len(a.values)
    per_grid = sum(run_steps(d, dt) for d in durations if d > 0 for dt in dts if dt > 0)
    return others * per_grid


def human_time(seconds: float) -> str:
    """3.2 s, 14 min, 5.1 h, 2.3 days."""
    if seconds < 120:
        return f"{seconds:.2g} s"
    if seconds < 2 * 3600:
        return f"{seconds / 60:.0f} min"
    if seconds < 2 * 86400:
        return f"{seconds / 3600:.1f} h"
    return f"{seconds / 86400:.3g} days"


def check_size(what: str, steps: int, limit: int, steps_per_s: float) -> None:
    """Refuse a job of more than ``limit`` steps, naming its size, a time estimate and the flag."""
    if steps > limit:
        raise UsageError(
            f"{what}: {steps:.3g} integration steps (about {human_time(steps / steps_per_s)} on "
            f"this machine) exceed the limit of {limit:.3g}; raise it with --max-steps {steps:.0f}"
            " if you mean it")
