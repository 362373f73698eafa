"""The `margins` subcommand: how far a preset is from failing, one knob at a time.

    handeye-dashboard margins PRESET [--json] [--band-px B] [--set KEY=VALUE ...]
        [--only NAME,...] [--candidates K] [--directions N] [--max-steps N]

Each margin (handeye_core/margins.py) is found by a k-section of its grid, every round one batch
of the compiled kernel. A run holds when it finishes, catches up and its worse-axis steady RMS is
<= B px. Prints one line per margin (the value, the first failing value and why it fails, the
grid's resolution), or with --json the margins by name with their details. Exit codes: 0 done;
2 bad input, a job over --max-steps, or a preset that does not hold the rule itself (one line,
before the search runs); 130 stopped by Ctrl-C (the brackets reached so far are printed).
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from handeye_core.limits import MAX_JOB_STEPS
from handeye_core.margins import (DEFAULT_BAND_PX, DEFAULT_CANDIDATES, DEFAULT_DIRECTIONS, NAMES,
                                  Margin, MarginResult, MarginSpec, check, search)

from app.cli.args import number
from app.cli.limits import BATCH_STEPS_PER_S, check_size, size_label
from app.cli.scaffold import (LongJob, add_preset_arguments, ctrl_c_flag, progress_bar,
                              resolve_preset)


def add_margins_arguments(p: argparse.ArgumentParser) -> None:
    """Arguments of `margins`."""
    add_preset_arguments(p, shortcuts=True,
                         set_help="override a preset key before the search, e.g. "
                                  "scenario.duration_s=20")
    p.add_argument("--json", action="store_true", help="print the margins as JSON")
    p.add_argument("--band-px", type=number(gt=0), default=DEFAULT_BAND_PX, metavar="B",
                   help="a run holds when its worse-axis steady RMS is <= B px "
                        "(default %(default)g)")
    p.add_argument("--only", default=",".join(NAMES), metavar="NAME,...",
                   help="the margins to measure (default: all of " + ", ".join(NAMES) + ")")
    p.add_argument("--candidates", type=number(int, ge=1), default=DEFAULT_CANDIDATES,
                   metavar="K", help="values of each margin run per round (default %(default)s)")
    p.add_argument("--directions", type=number(int, ge=1), default=DEFAULT_DIRECTIONS,
                   metavar="N", help="azimuths of the pose cone tested at each angle "
                                     "(default %(default)s)")
    p.add_argument("--max-steps", type=number(gt=0), default=MAX_JOB_STEPS, metavar="N",
                   help="refuse searches of more integration steps, over all their runs at "
                        "most, than this (default: %(default).0e)")


def _fmt(value: Any) -> str:
    if value is None:
        return "-"
    if isinstance(value, list):
        return "[" + ", ".join(_fmt(v) for v in value) + "]"
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def margin_line(m: Margin) -> str:
    """One margin in words: its value, where it fails and why, its grid and what it sets."""
    if m.value is None:
        return f"{m.name:<22} {m.reason}"
    if m.name == "jhat_factor":
        ends = []
        for side, out, why, end in zip(("below", "above"), m.outside, m.reason, m.to_end):
            ends.append(f"held to the search's end {side}" if end else
                        f"fails {side} at {_fmt(out)} ({why})")
        where = "; ".join(ends)
    else:
        where = "held to the search's end" if m.to_end else \
            f"fails at {_fmt(m.outside)} ({m.reason})"
    return (f"{m.name:<22} {_fmt(m.value):<18} {where}; catch-up {_fmt(m.catch_up_s)} s; "
            f"grid {m.resolution}; sets {m.keys}")


def print_result(source: str, kind: str, result: MarginResult) -> None:
    b = result.base
    print(f"margins of {source} ({kind}): a run holds when it finishes, catches up and its "
          f"worse-axis steady RMS is <= {result.spec.band_px:g} px; the preset itself: catch-up "
          f"{_fmt(b.catch_up_s)} s, steady RMS {_fmt(b.rms_px)} px")
    for m in result.margins.values():
        print(margin_line(m))


def cmd_margins(args: argparse.Namespace) -> int:
    """Run `margins`; the exit code (bad input raises PresetError, reported by main)."""
    source, preset = resolve_preset(args)
    only = tuple(n.strip() for n in str(args.only).split(",") if n.strip())
    spec = MarginSpec(args.band_px, int(args.candidates), int(args.directions), only)
    runs, steps = check(preset, spec, args.max_steps, source)  # counted, weighted, before any run
    check_size(size_label(f"margins {source} ({runs} runs at most)", preset), steps,
               int(args.max_steps), BATCH_STEPS_PER_S)
    with ctrl_c_flag() as interrupted:
        job = LongJob(None, interrupted)
        progress = job.progress(lambda f: f"{progress_bar(f)} {int(round(100 * f))} % of "
                                          f"{runs} runs at most  {job.elapsed_s:6.1f} s")
        result = search(preset, spec, source, args.max_steps, progress)
    print(f"\r{progress_bar(1.0)} {result.runs} runs in {result.rounds} rounds, "
          f"{result.elapsed_s:.1f} s" + (" (stopped: brackets so far)" if result.stopped else ""),
          file=sys.stderr)
    if args.json:
        print(json.dumps({"preset": source, "controller": preset.controller.kind,
                          **result.to_dict()}, indent=2))
    else:
        print_result(source, preset.controller.kind, result)
    return 130 if result.stopped else 0
