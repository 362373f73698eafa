"""Size limits of jobs, counted arithmetically before anything is built, allocated or run.

A job's size is counted in integration steps of ``sim.dt_s`` (``scenario.duration_s / sim.dt_s``
per run) and in runs. Past a limit the job is refused (PresetError, one line) with its size, an
estimated time and the flag that allows it, as a :class:`~handeye_core.errors.Problem` (the
command line names the flag, the dashboard where a larger job can run). The checks take counts, never the grids themselves,
so a refusal costs the same for 10 runs as for 10**14: every job's spec counts its own size
(:func:`handeye_core.sweep.check_sweep_size`, ``StudySpec.check``,
:func:`handeye_core.tune.check_tune_size`)
and calls these.

The defaults leave room for anything a user means to run: the model's longest run (36 000 s) at
the default 1 ms step is 3.6e7 steps, and a sweep of 10 000 runs of 60 s is 6e8.
"""

from __future__ import annotations

import math

from .errors import PresetError, Problem

#: Most integration steps of one run (``run``, each run of a sweep, study or tuning): 1e8.
MAX_RUN_STEPS = 100_000_000
#: Most integration steps of a whole sweep or study, over all its runs: 1e10.
MAX_JOB_STEPS = 10_000_000_000
#: Most runs of a sweep (a run of one step still costs a preset and a CSV row).
MAX_SWEEP_RUNS = 10_000_000
#: Most steps of a job that keeps every row in memory (report, replay): 2e6 rows, 288 MB.
MAX_RECORDED_STEPS = 2_000_000

#: Rough speeds on this 2-core machine, for the estimate in a refusal only (integration steps
#: per second), from the compiled kernel's figures in docs/speed.md measured under
#: load (benchmarks/bench_kernel.py): a single run at about 1.5 us per step, a batch at about
#: 1.2 us per run-step. Update them with the benchmark when the engine changes.
SINGLE_STEPS_PER_S = 6.0e5
BATCH_STEPS_PER_S = 8.0e5


#: Image mode (camera.measure = "image") renders and detects the marker in every camera frame, in
#: the kernel (raster.py): a frame costs as much as this rule's kernel steps. Its cost grows with
#: the marker's image (its rim's vertices and scan lines), the window drawn round it (per pixel),
#: the blur's window (per pixel and tap) and the noise (per pixel of the window): fitted to
#: benchmarks/bench_image_mode.py (docs/images-and-rig.md), in microseconds of the same run as
#: the kernel's projection frame, so the weight is a ratio that holds under any load.
KERNEL_STEP_US = 0.10  # the kernel's projection frame of paper-simulation (one step), us
IMAGE_FRAME_US = 0.8  # a frame's fixed cost
IMAGE_ACROSS_US = 0.19  # per px of the marker's diameter: the rim, its edges and scan lines
IMAGE_PIXEL_US = 0.003  # per pixel of the window: coverage, threshold, moments
BLUR_PIXEL_TAP_US = 0.0012  # per pixel of the blur's window and tap of its kernel
NOISE_PIXEL_US = 0.036  # per pixel of the window: a rounded Gaussian draw


def image_frame_steps(preset) -> int:
    """The kernel steps one camera frame of ``preset`` costs beyond its own steps: 0 in
    projection mode; in image mode the render and detection of a marker of its size at the
    hand's start depth (the job-size rule of every job, the command line's and the
    dashboard's)."""
    if preset.camera.measure != "image":
        return 0
    m = preset.marker
    across = preset.camera.fx * m.size_mm / preset.robot.start_depth_mm  # px
    blur_pad = math.ceil(4.0 * m.blur_px) + 2 if m.blur_px > 0 else 1
    pad = blur_pad + (3 + math.ceil(3.0 * m.blur_px) if m.sensor_noise_dn > 0 else 0)
    window = (across + 2 * pad + 2) ** 2  # px
    us = IMAGE_FRAME_US + IMAGE_ACROSS_US * across + IMAGE_PIXEL_US * window
    if m.blur_px > 0:
        taps = round(6 * m.blur_px + 1) | 1
        us += BLUR_PIXEL_TAP_US * taps * (across + 2 * blur_pad + 2) ** 2
    if m.sensor_noise_dn > 0:
        us += NOISE_PIXEL_US * window
    return math.ceil(us / KERNEL_STEP_US)


def weighted_steps(preset, steps: int) -> int:
    """A job's size in steps: ``steps`` integration steps of ``preset``'s runs, each image-mode
    camera frame counting :func:`image_frame_steps` more."""
    extra = image_frame_steps(preset)
    if not extra:
        return steps
    return steps + math.ceil(steps / preset.steps_per_frame) * extra


def size_label(what: str, preset) -> str:
    """A job's name in a refusal, saying when its frames are rendered (image mode)."""
    extra = image_frame_steps(preset)
    if not extra:
        return what
    return f"{what} (image mode: each camera frame counts {extra} steps more)"


def run_steps(duration_s: float, dt_s: float) -> int:
    """Integration steps of one run (a huge count for a step that is not > 0)."""
    if not dt_s > 0 or not math.isfinite(duration_s):
        return 10**18
    return max(1, math.ceil(duration_s / dt_s - 1e-9))


def human_time(seconds: float) -> str:
    """3.2 s, 14 min, 5.1 h, 2.3 days."""
    if seconds < 120:
        return f"{seconds:.2g} s"
    if seconds < 2 * 3600:
        return f"{seconds / 60:.0f} min"
    if seconds < 2 * 86400:
        return f"{seconds / 3600:.1f} h"
    return f"{seconds / 86400:.3g} days"


def check_steps(what: str, steps: int, limit: float, steps_per_s: float = BATCH_STEPS_PER_S,
                allow: str = "--max-steps") -> None:
    """Refuse a job of more than ``limit`` steps: a Problem of the job ``what`` with its size, a
    time estimate and ``allow``, the flag that allows more."""
    if steps > limit:
        raise PresetError([Problem(
            what, "", f"{steps:.3g} integration steps (about {human_time(steps / steps_per_s)} "
            f"on this machine) exceed the limit of {limit:.3g}", allow=allow, need=f"{steps:.0f}")])


def check_runs(what: str, runs: int, limit: float, allow: str = "--max-runs") -> None:
    """Refuse a job of more than ``limit`` runs: a Problem of the job ``what`` with its size and
    ``allow``, the flag that allows more."""
    if runs > limit:
        raise PresetError([Problem(what, "", f"{runs:.3g} runs exceed the limit of {limit:.3g}",
                                   allow=allow, need=str(runs))])


def describe_seeds(seeds: range | list[int] | tuple[int, ...]) -> str:
    """A bounded description of a seed list: ``[1, 2, 3]`` or ``1..100000 (100000 seeds)``."""
    if len(seeds) <= 8:
        return str(list(seeds))
    return f"{seeds[0]}..{seeds[-1]} ({len(seeds)} seeds)"
