"""`tune PRESET --over-poses ...`: robust tuning over a grid of camera poses (handeye_core.robust).

    handeye-dashboard tune PRESET --over-poses [--yaw A:B:N] [--pitch A:B:N] [--distance-mm A:B:N]
        [--aggregate worst|cvar:BETA|mean] [--evaluate active|full] [--also-from PRESET]
        [everything tune takes: --gains, --seeds, --budget-s, --generations, --w-*, --workers]
        --out NEW.toml

The poses are `study robustness`'s. The written preset records how it was found in
``[meta.tuned]`` and ``[meta.tuned.robust]`` (grid, aggregate, seeds, budget, generations,
optimiser (CMA-ES), cost, the worst / median steady RMS on the grid) and carries an [expect]
measured by a fresh headless run at the nominal pose. Bad input is one line and exit 2, before anything runs.
"""

from __future__ import annotations

import argparse
import sys

from handeye_core import expect as expectations
from handeye_core import presets
from handeye_core.limits import describe_seeds
from handeye_core.robust import (CHECK_EVERY, DEFAULT_MODE, DEFAULT_OPTIMISER, MAX_SET_RUNS,
                                 MODES, TuneStopped, parse_aggregate, pose_grid, robust_tune)
from handeye_core.study import DEFAULT_DURATION_S, DEFAULT_PITCH, DEFAULT_YAW
from handeye_core.sweep import expand_key
from handeye_core.tune import (CostWeights, default_keys, TuneInfeasible, check_tune,
                               check_tune_size, cost_text, dims_for, parse_ranges, tuning_seeds)

from app.cli.args import check_output, number, writing
from app.cli.limits import (BATCH_STEPS_PER_S, check_size, run_steps, size_label,
                            weighted_steps)
from app.cli.problems import cli_infeasible_line
from app.cli.scaffold import check_job_arguments, long_job, resolve_preset
from app.cli.tune_common import (bounds_report, finish_progress, nothing_improved, tune_limits,
                                  tune_line)


def add_over_poses_arguments(p: argparse.ArgumentParser) -> None:
    """The --over-poses arguments of `tune` (the rest are tune's own)."""
    g = p.add_argument_group("tuning over camera poses (docs/robust-tuning.md)")
    g.add_argument("--over-poses", action="store_true",
                   help="tune for the aggregate cost over a grid of camera poses (those of "
                        "`study robustness`) instead of the nominal pose")
    g.add_argument("--yaw", default=DEFAULT_YAW, metavar="A:B:N",
                   help=f"yaw offsets, deg (default {DEFAULT_YAW})")
    g.add_argument("--pitch", default=DEFAULT_PITCH, metavar="A:B:N",
                   help=f"pitch offsets, deg (default {DEFAULT_PITCH})")
    g.add_argument("--distance-mm", default=None, metavar="A:B:N",
                   help="camera distances from the work, mm (default: the preset's own)")
    g.add_argument("--aggregate", default="worst", metavar="worst|cvar:BETA|mean",
                   help="how the per-pose costs combine: the worst pose (default), the mean of "
                        "the worst 1-BETA of the poses, or the mean")
    g.add_argument("--evaluate", choices=MODES, default=DEFAULT_MODE,
                   help="each set on an active set of poses, checked on the full grid every "
                        f"--check-every generations, or on every pose (default {DEFAULT_MODE})")
    g.add_argument("--check-every", type=number(int, ge=1), default=CHECK_EVERY, metavar="G",
                   help="generations between full-grid checks of the active set "
                        "(default %(default)s)")
    g.add_argument("--also-from", action="append", metavar="PRESET", default=[],
                   help="also start from this preset's values of the tuned keys")
    g.add_argument("--max-runs", type=number(int, ge=1), default=MAX_SET_RUNS, metavar="N",
                   help="refuse grids of more runs (poses x seeds) per parameter set "
                        "(default %(default)s)")


def run_robust_tune(args: argparse.Namespace) -> int:
    """Run `tune --over-poses`; the exit code (bad input raises PresetError or UsageError)."""
    out = check_output("--out", args.out, (".toml",), "a preset file ends in .toml")
    source, base = resolve_preset(args)
    aggregate = parse_aggregate(args.aggregate)
    duration = args.duration if args.duration is not None else DEFAULT_DURATION_S
    run_s = duration if duration > 0 else base.scenario.duration_s
    check_size(size_label(f"tune {source}: each tuning run", base),
               weighted_steps(base, run_steps(run_s, base.sim.dt_s)),
               int(args.max_steps), BATCH_STEPS_PER_S)
    check_tune(base, run_s, source)  # the dashboard's Tune panel asks the same
    check_job_arguments(args)
    if args.generations is not None and args.generations < 1:
        raise presets.PresetError([f"--generations {args.generations}: must be >= 1"])
    grid = pose_grid(base, args.yaw, args.pitch, args.distance_mm, args.seeds,
                     duration if duration > 0 else None, int(args.max_runs))
    keys = tuple(args.gains) if args.gains else default_keys(base)
    limits = tune_limits(args, base)
    ranges = parse_ranges(args.range)
    dims_for(keys, ranges)  # a bad range is refused before the banner
    # the nominal pose's generation, counted before anything is built (the grid's own bound is
    # --max-runs per parameter set)
    check_tune_size(len(keys), args.popsize, args.seeds, args.max_generation_runs)
    starts = []
    for name in args.also_from:
        _, other = presets.resolve(name, args.presets_dir)
        starts.append({k: float(presets.get_key(other, expand_key(k)[0])) for k in keys})
    seeds = tuning_seeds(base, args.seeds)
    weights = CostWeights(catch=args.w_catch, chatter=args.w_chatter, effort=args.w_effort)
    banner = (f"tune {source} over poses: {grid.describe()}; {len(keys)} keys, seeds "
              f"{describe_seeds(seeds)}, "
              f"{aggregate}, {DEFAULT_OPTIMISER}, {args.evaluate} evaluation, budget "
              f"{args.budget_s:g} s"
              + (f", {args.generations} generations" if args.generations else "")
              + f"; hard limits: {limits.describe()}")
    label = f"{aggregate} cost"
    # The best so far is saved inside the job, before the cluster closes.
    with long_job(args, "tune", banner) as job:
        progress = job.progress(lambda p: tune_line(p, label))
        try:
            result = robust_tune(
                base, grid, keys, seeds, aggregate, budget_s=args.budget_s, weights=weights,
                popsize=args.popsize, base_name=source, progress=progress,
                executor=job.executor, max_generations=args.generations, chunk=args.chunk_size,
                mode=args.evaluate, check_every=args.check_every,
                starts=starts, limits=limits, ranges=ranges)
        except TuneInfeasible as exc:  # nothing is written
            print(f"\nhandeye-dashboard: {cli_infeasible_line(exc.line, limits)}", file=sys.stderr)
            return 1
        except TuneStopped as exc:  # Ctrl-C before the base preset's cost: not bad input
            print(f"\nhandeye-dashboard: {exc.problems[0]}", file=sys.stderr)
            return 130
        finish_progress(result, label)
        if nothing_improved(result, args, label):
            return 1
        # As the dashboard's Save and a plain tune: an [expect] measured by the tuned preset's own
        # run, at the nominal pose (the run validate makes).
        tuned, measured = expectations.measured_for_save(result.preset)
        with writing("--out", out):
            presets.save(tuned, out, measured.comment)
    if result.lost is not None:
        print(f"handeye-dashboard: {result.lost}; the best so far ({label} "
              f"{cost_text(result.cost_after)}) -> {args.out}", file=sys.stderr)
        return 1
    note = " (stopped)" if result.stopped else ""
    s = result.summary
    bounds_report(result)
    print(f"{label} {cost_text(result.cost_before)} -> {cost_text(result.cost_after)} after "
          f"{result.evaluations} parameter sets, {result.generations} generations in "
          f"{result.elapsed_s:.1f} s{note} -> {args.out}", file=sys.stderr)
    if s:
        px = lambda v: "—" if v is None else f"{v:.3g}"  # noqa: E731
        print(f"on the grid (tuning seeds): caught {s['caught']}/{s['in_view']} poses, median "
              f"steady RMS {px(s['median_steady_rms_px'])} px, worst "
              f"{px(s['worst_steady_rms_px'])} px", file=sys.stderr)
    peak = measured.metrics.command_peak_mm_s if measured.metrics is not None else None
    if peak is not None:
        print(f"peak command at the nominal pose (seed {base.noise.seed}): {peak:.3g} mm/s",
              file=sys.stderr)
    for key, value in result.values.items():
        print(f"  {key} = {value:.4g}")
    return 0
