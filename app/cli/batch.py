"""The `sweep` and `tune` subcommands of `handeye-dashboard` (wired in by app/cli.py).

    handeye-dashboard sweep PRESET --grid KEY=START:STOP:N [--grid ...] [--seeds K] --out FILE.csv
    handeye-dashboard tune PRESET [--gains KEY ...] [--budget-s S] [--seeds K] --out NEW.toml

Both print a progress line on stderr; Ctrl-C stops them, and they still write what they have
(the rows run so far; the best preset found so far). Exit codes: 0 done (also when stopped),
2 bad input (one line per problem).
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

from handeye_core import presets
from handeye_core.sweep import parse_grid, seeds_for, sweep
from handeye_core.tune import DEFAULT_GAINS, CostWeights, tune, tuning_seeds

from app.runtime.cluster import add_cluster_arguments, check_cluster_arguments, open_executor


def _throttled(interrupted: Callable[[], bool], line: Callable[..., str],
               every_s: float = 0.25) -> Callable[..., bool]:
    """A progress callback printing ``line(*args)`` at most every every_s seconds on stderr;
    it returns True (stop) once Ctrl-C was pressed."""
    last = {"t": -math.inf}

    def report(*args: object) -> bool:
        now = time.perf_counter()
        if now - last["t"] >= every_s or interrupted():
            last["t"] = now
            print(f"\r{line(*args)}", end="", file=sys.stderr, flush=True)
        return interrupted()

    return report


@contextmanager
def _ctrl_c_flag() -> Iterator[Callable[[], bool]]:
    """While inside, Ctrl-C sets a flag (read by the returned function) instead of raising."""
    hit = {"yes": False}

    def handler(signum, frame) -> None:  # noqa: ANN001
        hit["yes"] = True

    try:
        previous = signal.signal(signal.SIGINT, handler)
    except ValueError:  # not the main thread: no handler, no flag
        yield lambda: False
        return
    try:
        yield lambda: hit["yes"]
    finally:
        signal.signal(signal.SIGINT, previous)


def _bar(fraction: float, width: int = 24) -> str:
    n = int(round(max(0.0, min(1.0, fraction)) * width))
    return "[" + "#" * n + "." * (width - n) + "]"


def add_sweep_arguments(p: argparse.ArgumentParser) -> None:
    """Arguments of `sweep`."""
    p.add_argument("preset", help="a preset file or a built-in name")
    p.add_argument("--grid", action="append", required=True, metavar="KEY=START:STOP:N",
                   help="a swept key and N linearly spaced values; KEY=log:START:STOP:N for "
                        "geometric spacing; controller.*.NAME sets both axes. Repeat for more "
                        "axes (the grid is their product)")
    p.add_argument("--seeds", type=int, default=1, metavar="K",
                   help="noise seeds per grid point, starting at the preset's (default: 1)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="override a preset key before sweeping")
    p.add_argument("--out", required=True, help="the CSV file to write (one row per run)")
    p.add_argument("--presets-dir", help="folder searched for preset names before the built-ins")
    add_cluster_arguments(p)


def run_sweep(args: argparse.Namespace) -> int:
    """Run `sweep`; return the exit code (bad input raises PresetError, reported by main)."""
    source, base = presets.resolve(args.preset, args.presets_dir,
                                   presets.parse_set_args(args.set or []))
    axes = [parse_grid(g) for g in args.grid]
    if args.seeds < 1:
        raise presets.PresetError([f"--seeds {args.seeds}: must be >= 1"])
    if Path(args.out).suffix != ".csv":
        raise presets.PresetError([f"--out {args.out}: the sweep is written as .csv"])
    seeds = seeds_for(base, args.seeds)
    total = len(seeds)
    for a in axes:
        total *= len(a.values)
    print(f"sweep {source}: {total} runs of {base.scenario.duration_s:g} s "
          f"({' x '.join(str(len(a.values)) for a in axes)} grid x {len(seeds)} seeds)",
          file=sys.stderr)
    problems = check_cluster_arguments(args)
    if problems:
        raise presets.PresetError(problems)
    with open_executor(args.workers, args.scheduler) as executor:
        if executor is not None:
            print(f"sweep on {executor.description}", file=sys.stderr)
        start = time.perf_counter()
        with _ctrl_c_flag() as interrupted:
            progress = _throttled(interrupted, lambda f: (
                f"{_bar(f)} {int(round(f * total))}/{total} runs  "
                f"{time.perf_counter() - start:6.1f} s"))
            result = sweep(base, axes, seeds, progress=progress, executor=executor,
                           chunk=args.chunk_size)
    elapsed = time.perf_counter() - start
    result.write_csv(args.out)
    note = " (stopped: partial)" if result.stopped else ""
    print(f"\r{_bar(1.0 if not result.stopped else 0.0)} {len(result.rows)} rows in {elapsed:.1f} s"
          f"{note} -> {args.out}", file=sys.stderr)
    return 0


def add_tune_arguments(p: argparse.ArgumentParser) -> None:
    """Arguments of `tune`."""
    w = CostWeights()
    p.add_argument("preset", help="a preset file or a built-in name to start from")
    p.add_argument("--gains", nargs="+", metavar="KEY", default=None,
                   help="dotted keys to tune (controller.*.NAME ties both axes; default: the 13 "
                        "ADRC gains tied over both axes)")
    p.add_argument("--budget-s", type=float, default=60.0, help="wall-clock budget (default: 60)")
    p.add_argument("--seeds", type=int, default=3, metavar="K",
                   help="noise seeds the cost is averaged over: preset seed + 1 .. + K "
                        "(default: 3)")
    p.add_argument("--duration", type=float, default=30.0,
                   help="simulated seconds of each tuning run (default: 30; 0 = the preset's)")
    p.add_argument("--popsize", type=int, default=4,
                   help="differential-evolution population per tuned key (default: 4)")
    p.add_argument("--w-catch", type=float, default=w.catch, help="cost weight, px per s of catch-up")
    p.add_argument("--w-chatter", type=float, default=w.chatter,
                   help="cost weight, px per mm/s^2 of chatter")
    p.add_argument("--w-effort", type=float, default=w.effort,
                   help="cost weight, px per mm/s of RMS command")
    p.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="override a preset key before tuning")
    p.add_argument("--generations", type=int, default=None, metavar="G",
                   help="stop after G generations (a search independent of the machine's "
                        "speed; the budget still applies)")
    p.add_argument("--out", required=True, help="the tuned preset to write (.toml)")
    p.add_argument("--presets-dir", help="folder searched for preset names before the built-ins")
    add_cluster_arguments(p)


def run_tune(args: argparse.Namespace) -> int:
    """Run `tune`; return the exit code (bad input raises PresetError, reported by main)."""
    source, base = presets.resolve(args.preset, args.presets_dir,
                                   presets.parse_set_args(args.set or []))
    if Path(args.out).suffix != ".toml":
        raise presets.PresetError([f"--out {args.out}: a preset file ends in .toml"])
    if args.seeds < 1 or args.budget_s <= 0 or args.popsize < 1:
        raise presets.PresetError(["--seeds and --popsize must be >= 1, --budget-s > 0"])
    if base.controller.kind != "adrc":
        raise presets.PresetError([f"{source}: controller.kind: tune needs an ADRC preset "
                                   f"(got {base.controller.kind!r})"])
    seeds = tuning_seeds(base, args.seeds)
    weights = CostWeights(catch=args.w_catch, chatter=args.w_chatter, effort=args.w_effort)
    keys = tuple(args.gains) if args.gains else DEFAULT_GAINS
    duration = args.duration if args.duration and args.duration > 0 else None
    print(f"tune {source}: {len(keys)} keys, seeds {seeds}, budget {args.budget_s:g} s",
          file=sys.stderr)
    problems = check_cluster_arguments(args)
    if args.generations is not None and args.generations < 1:
        problems.append(f"--generations {args.generations}: must be >= 1")
    if problems:
        raise presets.PresetError(problems)
    with open_executor(args.workers, args.scheduler) as executor, \
            _ctrl_c_flag() as interrupted:
        if executor is not None:
            print(f"tune on {executor.description}", file=sys.stderr)
        progress = _throttled(interrupted, lambda p: (
            f"{_bar(p.fraction)} {p.elapsed_s:6.1f} s  gen {p.generation:3d}  evals "
            f"{p.evaluations:5d}  cost {p.base_cost:.4g} -> {p.best_cost:.4g}"))
        result = tune(base, keys, seeds, budget_s=args.budget_s, duration_s=duration,
                      weights=weights, popsize=args.popsize, base_name=source, progress=progress,
                      executor=executor, max_generations=args.generations,
                      chunk=args.chunk_size)
    presets.save(result.preset, args.out)
    note = " (stopped)" if result.stopped else ""
    print(f"\ncost {result.cost_before:.4g} -> {result.cost_after:.4g} after {result.evaluations} "
          f"parameter sets in {result.elapsed_s:.1f} s{note} -> {args.out}", file=sys.stderr)
    for key, value in result.values.items():
        print(f"  {key} = {value:.6g}")
    return 0
