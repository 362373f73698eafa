"""The `study robustness` subcommand: each preset over a grid of camera poses around its own.

    handeye-dashboard study robustness PRESET [PRESET ...] --out DIR [--yaw A:B:N] [--pitch A:B:N]
        [--distance-mm A:B:N] [--seeds K] [--duration S] [--workers N | --scheduler ADDRESS]

Writes DIR/robustness.csv (one row per preset x pose x seed), DIR/summary.json and, with
matplotlib installed (the [report] extra), DIR/robustness.png; prints one summary line per preset.
The poses are defined in handeye_core/poses.py. A progress line counts finished runs; Ctrl-C stops
and still writes what has finished, marked partial. Exit codes: 0 done (also when stopped),
1 the cluster was lost mid-study (one line; what finished is written, marked partial), 2 bad input
or a cluster that cannot be used (one line per problem).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from handeye_core import presets
from handeye_core.errors import OutputError
from handeye_core.limits import MAX_JOB_STEPS
from handeye_core.study import (DEFAULT_DURATION_S, DEFAULT_PITCH, DEFAULT_SEEDS, DEFAULT_YAW,
                                MAX_RUNS, StudyResult, run_study, spec_from)

from app.cli.args import check_output_folder, number, writing
from app.cli.scaffold import (add_preset_arguments, check_job_arguments, long_job, progress_bar,
                              resolve_presets)
from app.cli.study_figure import have_matplotlib, render
from app.runtime.cluster import add_cluster_arguments

OUTPUTS = ("robustness.csv", "summary.json", "robustness.png")


def add_study_arguments(p: argparse.ArgumentParser) -> None:
    """Arguments of `study` (one kind of study so far: robustness)."""
    sub = p.add_subparsers(dest="study", required=True, metavar="robustness")
    r = sub.add_parser("robustness", help="each preset over a grid of camera poses around its own")
    add_preset_arguments(r, many="+", what="preset files or built-in names",
                         set_help="override a key of every preset before the study")
    r.add_argument("--out", required=True, metavar="DIR",
                   help="folder for robustness.csv, robustness.png and summary.json")
    r.add_argument("--yaw", default=DEFAULT_YAW, metavar="A:B:N",
                   help="yaw offsets, deg: the camera swung about its own image-y axis around "
                        f"the work (default {DEFAULT_YAW})")
    r.add_argument("--pitch", default=DEFAULT_PITCH, metavar="A:B:N",
                   help="pitch offsets, deg: then about its own image-x axis (default "
                        f"{DEFAULT_PITCH})")
    r.add_argument("--distance-mm", default=None, metavar="A:B:N",
                   help="camera distances from the work along the optical axis, mm (default: "
                        "each preset's own, its robot.start_depth_mm)")
    r.add_argument("--seeds", type=int, default=DEFAULT_SEEDS, metavar="K",
                   help=f"noise seeds per pose, from the preset's (default {DEFAULT_SEEDS})")
    r.add_argument("--duration", type=float, default=DEFAULT_DURATION_S, metavar="S",
                   help=f"simulated seconds of each run (default {DEFAULT_DURATION_S:g}; 0 = each "
                        "preset's own)")
    r.add_argument("--max-runs", type=number(int, ge=1), default=MAX_RUNS,
                   help=f"refuse studies of more runs than this (default {MAX_RUNS})")
    r.add_argument("--max-steps", type=number(gt=0), default=MAX_JOB_STEPS, metavar="N",
                   help="refuse studies of more integration steps, over all their runs, than "
                        "this (default: %(default).0e)")
    add_cluster_arguments(r)


def write_outputs(result: StudyResult, out: Path) -> list[str]:
    """Write the CSV, the JSON and (with matplotlib) the PNG; the notes to print."""
    notes = []
    result.write_csv(out / "robustness.csv")
    summary = result.summary()
    presets.atomic_write_text(out / "summary.json", json.dumps(summary, indent=2) + "\n")
    if have_matplotlib():
        render(result.maps(), out / "robustness.png")
    else:
        notes.append("robustness.png not drawn: matplotlib is not installed "
                     "(pip install -e \".[report]\")")
    return notes


def run_study_cmd(args: argparse.Namespace) -> int:
    """Run `study robustness`; the exit code (bad input raises PresetError, reported by main)."""
    check_job_arguments(args)  # before anything is loaded or created
    loaded = [(name, preset) for name, _, preset in resolve_presets(args)]
    names = [n for n, _ in loaded]
    if len(set(names)) != len(names):
        raise presets.PresetError([f"study: a preset is given twice ({', '.join(names)})"])
    duration = args.duration if args.duration else None
    spec = spec_from(loaded, args.yaw, args.pitch, args.distance_mm, args.seeds, duration)
    spec.check(args.max_runs, args.max_steps)  # counted first: a huge grid is refused at once
    out = check_output_folder("--out", args.out)
    length = f"{duration:g} s" if duration else "each preset's own length"
    n_dist = len(spec.distances) if spec.distances else 1
    total = spec.runs
    banner = (f"study robustness: {len(loaded)} preset(s) x {len(spec.yaw)} yaw x "
              f"{len(spec.pitch)} pitch x {n_dist} distance(s) x {spec.seeds} seed(s) = "
              f"{total} runs of {length}")
    # The study stops at its next progress report after Ctrl-C (the chunks in flight are
    # cancelled), and the outputs are written inside the job, before the cluster closes.
    with long_job(args, "study", banner) as job:
        result, runs = run_study(spec, job.executor, job.runs_progress(total), args.chunk_size)
        try:
            with writing("--out", out):
                notes = write_outputs(result, out)
        except OutputError:
            print(file=sys.stderr)  # end the progress line: the problem gets a line of its own
            raise
        note = " (stopped: partial)" if result.stopped else ""
        print(f"\r{progress_bar(len(result.rows) / max(1, total))} {len(result.rows)}/{total} "
              f"runs in {result.elapsed_s:.1f} s{note} -> {out}/", file=sys.stderr)
        for m in result.maps():
            print(m.line(), flush=True)
        for n in notes:
            print(n, file=sys.stderr)
    if runs.lost is not None:
        print(f"handeye-dashboard: {runs.lost}; {len(result.rows)} finished runs written "
              f"(partial) -> {out}/", file=sys.stderr)
        return 1
    return 0
