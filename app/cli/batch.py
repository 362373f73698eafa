"""The `sweep` and `tune` subcommands of `handeye-dashboard` (wired in by app/cli/main.py).

    handeye-dashboard sweep PRESET --grid KEY=START:STOP:N [--grid ...] [--seeds K] --out FILE.csv
    handeye-dashboard tune PRESET [--gains KEY ...] [--budget-s S] [--seeds K]
        [--max-speed-mm-s V] [--fov-margin-px M|off] [--range KEY=LO:HI ...] --out NEW.toml

Both print a progress line on stderr; Ctrl-C stops them, and they still write what they have
(the runs finished so far, then a last line ``# partial: ...``; the best preset found so far).
A sweep streams its rows to disk, so memory does not grow with the grid. Exit codes: 0 done (also
when stopped), 1 the cluster was lost mid-job (one line; the finished rows, or the best preset so
far, written as after Ctrl-C) or a tune found no gains within its hard limits (one line with the
least violation, nothing written), 2 bad input (one line per problem), a job over its limits
included.
"""

from __future__ import annotations

import argparse
import csv
import sys

from handeye_core import presets
from handeye_core.execution import ExecutorLost
from handeye_core.expect import measured_for_save
from handeye_core.limits import describe_seeds
from handeye_core.metrics import Metrics
from handeye_core.params import Preset
from handeye_core.sim import simulate
from handeye_core.sweep import (SEED_KEY, check_sweep, check_sweep_size, iter_sweep, parse_grid,
                                seeds_for, sweep_columns, sweep_row, validate_axes)
from handeye_core.tune import (MAX_GENERATION_RUNS, default_keys, CostWeights, HardLimits,
                               TuneInfeasible, check_tune, check_tune_size, cost_text, dims_for,
                               parse_ranges, tune, tuning_seeds)

from app.cli.args import UsageError, check_output, number, writing
from app.cli.limits import (BATCH_STEPS_PER_S, MAX_RUN_STEPS, MAX_SWEEP_RUNS, MAX_SWEEP_STEPS,
                            check_size, run_steps, size_label, weighted_steps)
from app.cli.problems import cli_infeasible_line
from app.cli.scaffold import (add_preset_arguments, check_job_arguments, long_job, progress_bar,
                              resolve_preset)
from app.cli.robust import add_over_poses_arguments, run_robust_tune
from app.cli.sweep_figure import PNG_METRICS, write_png
from app.gui.widgets import heatmap
from app.cli.tune_common import (add_limit_arguments, add_write_unchanged_argument, bounds_report,
                                 finish_progress, nothing_improved, tune_limits, tune_line)
from app.runtime.cluster import add_cluster_arguments


def add_sweep_arguments(p: argparse.ArgumentParser) -> None:
    """Arguments of `sweep`."""
    add_preset_arguments(p, set_help="override a preset key before sweeping")
    p.add_argument("--grid", action="append", required=True, metavar="KEY=START:STOP:N",
                   help="a swept key and N linearly spaced values; KEY=log:START:STOP:N for "
                        "geometric spacing; controller.*.NAME sets both axes. Repeat for more "
                        "axes (the grid is their product). noise.seed may be an axis (then "
                        "--seeds must be 1)")
    p.add_argument("--seeds", type=number(int, ge=1), default=1, metavar="K",
                   help="noise seeds per grid point, starting at the preset's (default: 1)")
    p.add_argument("--out", required=True,
                   help="the CSV file to write (one row per run; a last line '# partial: ...' "
                        "when stopped early)")
    p.add_argument("--png", metavar="FILE",
                   help="also draw the heat map of a 1- or 2-key sweep into FILE (.png): the "
                        "keys' values as ticks, a colour bar in the metric's unit, the best cell "
                        "outlined")
    p.add_argument("--png-metric", default="steady_rms_px", choices=sorted(PNG_METRICS),
                   help="the metric the PNG shows, mean over the seeds (worse axis of x / y; "
                        "default: %(default)s)")
    p.add_argument("--png-colour-top", type=number(), metavar="V",
                   help="a fixed colour scale, so two sweeps' maps compare: V (in the metric's "
                        "unit) is yellow; from V / 100, log, as the dashboard's Map colour top "
                        "(default: the map's own range)")
    p.add_argument("--png-colour-bottom", type=number(), metavar="V",
                   help="with --png-colour-top: V is dark (log when V > 0 and the span is over "
                        "a decade)")
    p.add_argument("--max-steps", type=number(gt=0), default=MAX_SWEEP_STEPS, metavar="N",
                   help="refuse a sweep of more integration steps, over all its runs, than this "
                        "(default: %(default).0e)")
    p.add_argument("--max-run-steps", type=number(gt=0), default=MAX_RUN_STEPS, metavar="N",
                   help="refuse a sweep whose longest run has more integration steps than this "
                        "(default: %(default).0e, as `run`)")
    p.add_argument("--max-runs", type=number(gt=0), default=MAX_SWEEP_RUNS, metavar="N",
                   help="refuse a sweep of more runs than this (default: %(default).0e)")
    add_cluster_arguments(p)


#: Runs per call of the batch engine in an in-process CLI sweep. Setting up a batch cannot be
#: interrupted, and costs about 1 ms per member on a loaded machine: 256 keeps Ctrl-C answered
#: within about a second, and the compiled kernel steps members one by one, so bigger batches gain
#: little. On a cluster the executor sizes the chunks (handeye_core.execution.chunk_size).
CLI_CHUNK = 256


def png_scale(args: argparse.Namespace) -> heatmap.Scale | None:
    """The fixed colour scale --png-colour-top / --png-colour-bottom ask for (None: the map's own
    range); UsageError, one line, when they cannot make one."""
    top, bottom = args.png_colour_top, args.png_colour_bottom
    if top is None and bottom is None:
        return None
    if args.png is None:
        raise UsageError("--png-colour-top and --png-colour-bottom are for --png")
    if top is None:
        raise UsageError(f"--png-colour-bottom {bottom:g}: give --png-colour-top too")
    if bottom is None and not top > 0:
        raise UsageError(f"--png-colour-top {top:g}: must be > 0 (the scale runs, log, from "
                         f"top / 100), or give --png-colour-bottom")
    if bottom is not None and not bottom < top:
        raise UsageError(f"--png-colour-bottom {bottom:g}: must be below --png-colour-top "
                         f"{top:g}")
    return heatmap.fixed_scale(top, bottom)


def run_sweep(args: argparse.Namespace) -> int:
    """Run `sweep`; return the exit code (bad input raises PresetError or UsageError)."""
    out = check_output("--out", args.out, (".csv",), "the sweep is written as .csv")
    png = None if args.png is None else check_output("--png", args.png, (".png",),
                                                     "the heat map is written as .png")
    source, base = resolve_preset(args)
    axes = [parse_grid(g) for g in args.grid]
    seeds = seeds_for(base, args.seeds)
    if png is not None and len(axes) > 2:
        raise presets.PresetError([f"--png: a heat map shows 1 or 2 keys (this sweep has "
                                   f"{len(axes)}); sweep fewer keys or drop --png"])
    scale = png_scale(args)
    steady = args.png_metric if png is not None and args.png_metric.startswith("steady") else None
    # the dashboard's Sweep panel asks the same
    check_sweep(base, axes, seeds, steady, source=source)
    check_job_arguments(args)
    validate_axes(base, axes)  # a bad key or value is reported before the banner
    # counted from the axes' lengths and ends: nothing of the grid is built before this
    # (image-mode frames weighted in the count: the core's rule)
    total = check_sweep_size(base, axes, args.seeds, f"sweep {source}", args.max_steps,
                             args.max_runs, args.max_run_steps)
    n_seeds = 1 if any(a.key == SEED_KEY for a in axes) else len(seeds)
    banner = (f"sweep {source}: {total} runs of {base.scenario.duration_s:g} s "
              f"({' x '.join(str(len(a)) for a in axes)} grid x {n_seeds} seeds)")
    keys = [a.key for a in axes]
    stopped = False
    rows = 0
    note: str | None = None
    bad_point: presets.PresetError | None = None
    lost: str | None = None
    kept: list[dict] = []  # the rows the PNG is drawn from (only with --png)
    # The rows stream through the one atomic writer: FILE.csv is the old file or the whole new one;
    # a partial one ends with a '# partial: ...' line, so it is never mistaken for a whole one.
    with writing("--out", out), presets.atomic_writer(out) as handle:
        writer = csv.DictWriter(handle, fieldnames=list(sweep_columns(axes)), lineterminator="\n")
        writer.writeheader()
        with long_job(args, "sweep", banner) as job:
            ex = job.executor
            chunk = args.chunk_size or (CLI_CHUNK if ex is None else None)
            try:
                for run in iter_sweep(base, axes, seeds, job.runs_progress(total), ex, chunk):
                    row = sweep_row(keys, run.point, run.seed, run.metrics)
                    writer.writerow({k: ("" if v is None else v) for k, v in row.items()})
                    rows += 1
                    if png is not None:
                        kept.append({**row, "seed": run.seed})
            except presets.PresetError as exc:  # a point the axis checks did not sample
                bad_point = exc
            except ExecutorLost as exc:  # the finished rows are kept, as after Ctrl-C
                lost = str(exc)
            stopped = job.interrupted()
            elapsed = job.elapsed_s
        if bad_point is not None:
            note = f"stopped at an invalid grid point after {rows} of {total} runs"
        elif lost is not None:
            note = f"stopped: {lost}, after {rows} of {total} runs"
        elif stopped or rows < total:
            note = f"stopped by Ctrl-C after {rows} of {total} runs"
        if note is not None:
            handle.write(f"# partial: {note}; each row is a whole run\n")
    if bad_point is not None:
        print(f"\n{rows} rows (partial) -> {out}", file=sys.stderr)
        raise bad_point
    if lost is not None:
        print(f"\nhandeye-dashboard: {lost}; {rows} finished rows written (partial) -> {out}",
              file=sys.stderr)
        return 1
    done = " (stopped: partial)" if note else ""
    print(f"\r{progress_bar(rows / max(1, total))} {rows} rows in {elapsed:.1f} s{done} -> "
          f"{out}", file=sys.stderr)
    if png is not None:
        run_seeds = sorted({r["seed"] for r in kept}) or list(seeds)
        with writing("--png", png):
            write_png(png, axes, run_seeds, kept, args.png_metric, scale)
        print(f"heat map of {args.png_metric} -> {png}", file=sys.stderr)
    return 0


def _keys(text: str) -> list[str]:
    keys = [k.strip() for k in text.split(",") if k.strip()]
    if not keys:
        raise argparse.ArgumentTypeError(f"must be a dotted key or a comma-separated list (got {text!r})")
    return keys


def add_tune_arguments(p: argparse.ArgumentParser) -> None:
    """Arguments of `tune`."""
    w = CostWeights()
    add_preset_arguments(p, what="a preset file or a built-in name to start from",
                         set_help="override a preset key before tuning")
    p.add_argument("--gains", action="extend", type=_keys, metavar="KEY[,KEY...]", default=None,
                   help="dotted keys to tune, comma-separated or repeated (controller.*.NAME ties "
                        "both axes; default: the 13 ADRC gains tied over both axes)")
    p.add_argument("--budget-s", type=number(gt=0), default=60.0, metavar="S",
                   help="wall-clock budget, s (default: %(default)g)")
    p.add_argument("--seeds", type=number(int, ge=1), default=3, metavar="K",
                   help="noise seeds the cost is averaged over: preset seed + 1 .. + K "
                        "(default: %(default)s)")
    p.add_argument("--duration", type=number(ge=0), default=None, metavar="S",
                   help="simulated seconds of each tuning run (default: 30, with --over-poses "
                        "the study's 20; 0 = the preset's)")
    p.add_argument("--popsize", type=number(int, ge=1), default=4,
                   help="differential-evolution population per tuned key (default: %(default)s; "
                        "--over-poses uses CMA-ES's own, 4 + 3 ln keys)")
    p.add_argument("--w-catch", type=number(ge=0), default=w.catch, metavar="W",
                   help="cost weight, px per s of catch-up (default: %(default)g)")
    p.add_argument("--w-chatter", type=number(ge=0), default=w.chatter, metavar="W",
                   help="cost weight, px per mm/s^2 of chatter (default: %(default)g)")
    p.add_argument("--w-effort", type=number(ge=0), default=w.effort, metavar="W",
                   help="cost weight, px per mm/s of RMS command (default: %(default)g)")
    p.add_argument("--generations", type=int, default=None, metavar="G",
                   help="stop after G generations (a search independent of the machine's "
                        "speed; the budget still applies)")
    add_limit_arguments(p)
    add_write_unchanged_argument(p)
    p.add_argument("--out", required=True, help="the tuned preset to write (.toml)")
    p.add_argument("--max-steps", type=number(gt=0), default=MAX_RUN_STEPS, metavar="N",
                   help="refuse tuning runs of more integration steps each than this "
                        "(default: %(default).0e)")
    p.add_argument("--max-generation-runs", type=number(gt=0), default=MAX_GENERATION_RUNS,
                   metavar="N", help="refuse a tune of more runs per generation (population x "
                                     "seeds) than this (default: %(default).0e)")
    add_cluster_arguments(p)
    add_over_poses_arguments(p)


def effort_report(base: Preset, tuned: Metrics | None, limits: HardLimits) -> str:
    """Peak command (before the loop's limits) and RMS command of the tuned preset's own run
    against the base's (same seed), and the hard speed limit the tune kept."""
    if tuned is None or tuned.diverged:
        return "effort: the tuned preset's own run was not measured (too long) or diverged"
    b = simulate(base).metrics
    fmt = lambda pair: " / ".join("—" if v is None else f"{v:.3g}" for v in pair)  # noqa: E731
    one = lambda v: "—" if v is None else f"{v:.3g}"  # noqa: E731
    rule = (f"hard limit {limits.max_speed_mm_s:g} mm/s on every tuning run"
            if limits.max_speed_mm_s is not None else
            "no speed limit (--max-speed-mm-s, or the preset's robot.speed_limit_mm_s)")
    return (f"effort of the preset's own run (seed {base.noise.seed}), base -> tuned:\n"
            f"  RMS u_x / u_y       {fmt(b.effort_rms_mm_s)} -> {fmt(tuned.effort_rms_mm_s)} mm/s\n"
            f"  peak command |u|    {one(b.command_peak_mm_s)} -> {one(tuned.command_peak_mm_s)} "
            f"mm/s (before the loop's limits; {rule})\n"
            f"  image peak |p_x| / |p_y|  {fmt(b.image_peak_px)} -> {fmt(tuned.image_peak_px)} px")


def run_tune(args: argparse.Namespace) -> int:
    """Run `tune`; return the exit code (bad input raises PresetError or UsageError)."""
    if args.over_poses:
        return run_robust_tune(args)
    if args.duration is None:
        args.duration = 30.0
    out = check_output("--out", args.out, (".toml",), "a preset file ends in .toml")
    source, base = resolve_preset(args)
    run_s = args.duration if args.duration > 0 else base.scenario.duration_s
    check_size(size_label(f"tune {source}: each tuning run", base),
               weighted_steps(base, run_steps(run_s, base.sim.dt_s)),
               int(args.max_steps), BATCH_STEPS_PER_S)
    check_tune(base, run_s, source)  # the dashboard's Tune panel asks the same
    keys = tuple(args.gains) if args.gains else default_keys(base)
    # counted before anything is built
    check_tune_size(len(keys), args.popsize, args.seeds, args.max_generation_runs)
    seeds = tuning_seeds(base, args.seeds)
    weights = CostWeights(catch=args.w_catch, chatter=args.w_chatter, effort=args.w_effort)
    duration = args.duration if args.duration and args.duration > 0 else None
    if args.generations is not None and args.generations < 1:
        raise presets.PresetError([f"--generations {args.generations}: must be >= 1"])
    limits = tune_limits(args, base)
    ranges = parse_ranges(args.range)
    dims_for(keys, ranges)  # a bad range is refused before the banner
    banner = (f"tune {source}: {len(keys)} keys, seeds {describe_seeds(seeds)}, budget "
              f"{args.budget_s:g} s"
              + (f", {args.generations} generations" if args.generations else "")
              + f"; hard limits: {limits.describe()}")
    # The best so far is saved inside the job, before the cluster closes.
    with long_job(args, "tune", banner) as job:
        progress = job.progress(tune_line)
        try:
            result = tune(base, keys, seeds, budget_s=args.budget_s, duration_s=duration,
                          weights=weights, popsize=args.popsize, base_name=source,
                          progress=progress, executor=job.executor,
                          max_generations=args.generations, chunk=args.chunk_size,
                          limits=limits, ranges=ranges)
        except TuneInfeasible as exc:  # nothing is written
            print(f"\nhandeye-dashboard: {cli_infeasible_line(exc.line, limits)}", file=sys.stderr)
            return 1
        finish_progress(result)
        if nothing_improved(result, args):
            return 1
        # As the dashboard's Save: an [expect] measured by the tuned preset's own run.
        saved, measured = measured_for_save(result.preset)
        with writing("--out", out):
            presets.save(saved, out, measured.comment)
    if result.lost is not None:
        print(f"handeye-dashboard: {result.lost}; the best so far (cost "
              f"{cost_text(result.cost_after)} after {result.evaluations} parameter sets) -> "
              f"{args.out}", file=sys.stderr)
        return 1
    print(effort_report(base, measured.metrics, limits), file=sys.stderr)
    bounds_report(result)
    note = " (stopped)" if result.stopped else ""
    print(f"cost {cost_text(result.cost_before)} -> {cost_text(result.cost_after)} after "
          f"{result.evaluations} parameter sets, {result.generations} generations in "
          f"{result.elapsed_s:.1f} s{note} -> {args.out}", file=sys.stderr)
    for key, value in result.values.items():
        print(f"  {key} = {value:.4g}")
    return 0
