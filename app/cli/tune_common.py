"""What `tune` and `tune --over-poses` share: the hard-limit arguments and the progress and result
lines (their figures rounded for people, the last progress line equal to the result's)."""

from __future__ import annotations

import argparse
import sys

from handeye_core.params import Preset
from handeye_core.tune import (FOV_MARGIN_PX, HardLimits, TuneProgress, TuneResult, cost_text,
                               hard_limits)

from app.cli.args import number
from app.cli.scaffold import progress_bar


def add_write_unchanged_argument(p: argparse.ArgumentParser) -> None:
    """--write-unchanged: write the output even when the tune lowered no cost."""
    p.add_argument("--write-unchanged", action="store_true",
                   help="write --out even when the search found nothing better than the start "
                        "preset (by default such a tune says so, writes nothing and exits 1)")


def nothing_improved(result: TuneResult, args: argparse.Namespace, label: str = "cost") -> bool:
    """True, after saying so on stderr, when the tune lowered no cost and --write-unchanged was
    not given: the caller then writes nothing and exits 1."""
    if result.cost_after < result.cost_before or args.write_unchanged:
        return False
    stopped = " (stopped)" if result.stopped else ""
    print(f"\nhandeye-dashboard: no improvement: {label} {cost_text(result.cost_before)} -> "
          f"{cost_text(result.cost_after)} after {result.evaluations} parameter sets, "
          f"{result.generations} generations in {result.elapsed_s:.1f} s{stopped}; nothing "
          f"written to {args.out} (raise --budget-s, tune fewer gains, or give --write-unchanged)",
          file=sys.stderr)
    return True


def add_limit_arguments(p: argparse.ArgumentParser) -> None:
    """--max-speed-mm-s, --fov-margin-px and --range of `tune`."""
    g = p.add_argument_group("hard limits: gains breaking one are never returned (docs/tuning.md)")
    g.add_argument("--max-speed-mm-s", type=number(ge=0), default=None, metavar="V",
                   help="the peak speed |(u_x, u_y)| the law may command on every tuning run, "
                        "before the loop's own limits cut it, mm/s (default: the preset's "
                        "robot.speed_limit_mm_s when set, else none; 0: none)")
    g.add_argument("--fov-margin-px", type=_margin, default=FOV_MARGIN_PX, metavar="M|off",
                   help="the hand's image stays M px inside the image's edge on every tuning "
                        "run (default: %(default)g; off: no field-of-view rule)")
    p.add_argument("--range", action="append", default=[], metavar="KEY=LO:HI",
                   help="search KEY (one of the tuned keys) between LO and HI instead of its "
                        "field's ui range; repeatable. The tune names the keys that end on a "
                        "bound: widen their range with this")


def _margin(text: str) -> float | None:
    """--fov-margin-px: a number of px >= 0, or off (no field-of-view rule)."""
    if text.strip().lower() == "off":
        return None
    return number(ge=0)(text)


def tune_limits(args: argparse.Namespace, base: Preset) -> HardLimits:
    """The hard limits the tune arguments ask for (PresetError naming a bad flag)."""
    return hard_limits(base, args.max_speed_mm_s, args.fov_margin_px)


def tune_line(p: TuneProgress, label: str = "cost") -> str:
    """The progress line of a tune; the same figures as its result line at the end."""
    costs = "evaluating the base preset" if p.base_cost != p.base_cost else \
        f"{label} {cost_text(p.base_cost)} -> {cost_text(p.best_cost)}"  # NaN: not yet known
    return (f"{progress_bar(p.fraction)} {p.elapsed_s:5.1f} s  gen {p.generation:3d}  sets "
            f"{p.evaluations:5d}  {costs}")


def finish_progress(result: TuneResult, label: str = "cost") -> None:
    """Redraw the progress line with the result's figures (the throttled line may lag them)."""
    print(f"\r{tune_line(result.final_progress(), label):<100}", file=sys.stderr)


def bounds_report(result: TuneResult) -> None:
    """The line naming the tuned keys that ended on a bound of their range (if any)."""
    if result.bounds_hint:
        print(result.bounds_hint, file=sys.stderr)
