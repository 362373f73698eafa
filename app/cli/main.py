"""The `handeye-dashboard` command: serve the dashboard (default), run, validate, schema, export.

Exit codes: 0 success; 1 a preset failed its [expect] (validate), a run diverged (run) or a tune
found no gains within its hard limits (tune: one line, nothing written);
2 bad input (invalid preset, unknown name, bad --set, a bad number or output path, a job over its
--max-steps limit, a Dask cluster that cannot be used: unreachable scheduler, not a scheduler,
workers with other code), reported one line per problem, never a traceback; 1 also when a cluster
is lost mid-job (its scheduler or every worker gone: one line, and what finished is written as
after Ctrl-C); 130 stopped by Ctrl-C.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from handeye_core import presets
from handeye_core.errors import OutputError
from handeye_core.execution import ExecutorLost
from handeye_core.files import path_refusal
from handeye_core.metrics import Metrics, check_expect
from handeye_core.params import Preset
from handeye_core.sim import Simulation
from handeye_core.trace import TraceWriter

from app.cli.args import Parser, UsageError, check_output, number, print_problems, writing
from app.cli.limits import (MAX_RUN_STEPS, SINGLE_STEPS_PER_S, check_size, run_steps,
                            size_label, weighted_steps)
from app.cli.problems import cli_lines
from app.cli.scaffold import add_preset_arguments, resolve_preset
from app.runtime.cluster import ClusterError
from app.runtime.paths import default_presets_dir

#: Each subcommand: (the module holding it, its add-arguments function, its command function,
#: its help line). A module is imported only when its subcommand is parsed, so a warm `run` does
#: not load what sweep, tune, study, report or serve need (scipy.optimize, viser, matplotlib).
COMMANDS: dict[str, tuple[str, str, str, str]] = {
    "serve": ("app.cli.serve", "add_serve_arguments", "serve",
              "start the browser dashboard (the default)"),
    "run": (__name__, "add_run_arguments", "cmd_run", "run a preset headless and print its metrics"),
    "validate": (__name__, "add_validate_arguments", "cmd_validate",
                 "check presets against their own [expect] tables"),
    "schema": (__name__, "add_schema_arguments", "cmd_schema",
               "print the JSON Schema of preset files"),
    "sweep": ("app.cli.batch", "add_sweep_arguments", "run_sweep", "run a grid of parameter sets"),
    "tune": ("app.cli.batch", "add_tune_arguments", "run_tune",
             "auto-tune gains (differential evolution; CMA-ES with --over-poses)"),
    "study": ("app.cli.study", "add_study_arguments", "run_study_cmd",
              "studies over many runs: robustness (the controllers over a grid of camera poses)"),
    "margins": ("app.cli.margins", "add_margins_arguments", "cmd_margins",
                "measure the margins of the nonlinear loop (Ĵ factor, delay, noise, speed limit, "
                "camera pose)"),
    "report": ("app.cli.report", "add_report_arguments", "cmd_report",
               "the paper's figures (PNG, SVG), metrics.csv and index.html of presets"),
    "replay": ("app.cli.report", "add_replay_arguments", "cmd_replay",
               "re-run a tuning session exactly (trace, figures, 3D recording)"),
    "bode": ("app.cli.bode", "add_bode_arguments", "cmd_bode",
             "the closed loop's frequency response (measured; the LADRC's analytic loop beside)"),
    "export": ("app.cli.export", "add_export_arguments", "cmd_export",
               "write a preset's controller as dependency-free C for a robot"),
    "rig": ("app.rig.serve", "add_rig_arguments", "cmd_rig",
            "drive a camera and an arm (or their simulations) with the same controller, safely"),
}
SUBCOMMANDS = tuple(COMMANDS)


def _fmt(value: Any, digits: int = 3) -> str:
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, (list, tuple)):
        return " / ".join(_fmt(v, digits) for v in value)
    if isinstance(value, float):
        return f"{value:.{digits}g}"
    return str(value)


def no_steady_window(m: Metrics, preset: Preset) -> str | None:
    """Why a run has no steady figures when it ended before the steady window, else None."""
    settle = preset.metrics.settle_s
    if m.diverged or None not in m.steady_rms_px or m.duration_s > settle:
        return None
    return (f"no steady window: the run covered {m.duration_s:.3g} s, the window starts at "
            f"metrics.settle_s = {settle:g} s")


def measurement_line(m: Metrics, preset: Preset) -> str:
    """How the hand was measured, and in image mode how many frames had no detection."""
    if preset.camera.measure == "image":
        return (f"image (each frame rendered, the marker found by blob detection): "
                f"{m.lost_frames} lost frame(s) of {m.steps}")
    if preset.camera.measure == "mujoco":
        return (f"mujoco (each frame rendered by MuJoCo, the marker found by blob detection): "
                f"{m.lost_frames} lost frame(s) of {m.steps}")
    return "projection (the exact projection of the hand, + noise)"


def format_metrics(m: Metrics, preset: Preset) -> str:
    """Human-readable metrics, one per line. A camera frame is one measurement and command; an
    integration step is one sim.dt_s of the hand's motion (several per frame when
    camera.frame_period_s > sim.dt_s)."""
    frame_ms = preset.frame_dt_s * 1e3
    steps = m.steps * preset.steps_per_frame
    steady_why = no_steady_window(m, preset)
    rows = [
        ("status", m.status + (f" at t = {m.diverged_at_s:.3f} s: {m.diverge_reason}" if m.diverged
                               else f" at t = {m.lost_at_s:.3f} s: {m.lost_reason}"
                               if m.status == "lost" else "")),
        ("measurement", measurement_line(m, preset)),
        ("simulated", f"{m.duration_s:.3f} s: {m.steps} camera frames of {frame_ms:g} ms "
                      f"({steps} integration steps of {preset.sim.dt_s * 1e3:g} ms)"),
        ("catch-up time (s)", _fmt(m.catch_up_s)),
        ("steady RMS error x / y (px)", steady_why or _fmt(m.steady_rms_px)),
        ("steady max error x / y (px)", steady_why or _fmt(m.steady_max_px)),
        ("reach time (s)", _fmt(m.reach_s)),
        ("final error (px)", _fmt(m.final_error_px)),
        ("effort RMS u_x / u_y (mm/s)", _fmt(m.effort_rms_mm_s)),
        ("effort max u_x / u_y (mm/s)", _fmt(m.effort_max_mm_s)),
        ("chatter u_x / u_y (mm/s^2)", _fmt(m.chatter_mm_s2)),
    ]
    if preset.robot.speed_limit_mm_s > 0:
        rows.append(("clipped frames", f"{m.clipped_frames} of {m.steps} (speed limit "
                                       f"{preset.robot.speed_limit_mm_s:g} mm/s, workspace)"))
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{width}}  {v}" for k, v in rows)


def format_events(m: Metrics) -> str:
    """One line per disturbance event: when, what, its peak error, recovery and error integral."""
    lines = []
    for e in m.events:
        rec = "not recovered" if e.recovery_s is None else f"recovered in {e.recovery_s:.2f} s"
        lines.append(f"event at {e.t0_s:g} s ({e.kind}): peak |e| {_fmt(e.peak_px)} px, {rec}, "
                     f"integral of |e| {_fmt(e.iae_px_s)} px s")
    return "\n".join(lines)


def cmd_run(args: argparse.Namespace) -> int:
    """Run one preset headless and print its metrics (and write its trace)."""
    if args.out is not None:
        check_output("--out", args.out, (".csv", ".npz"), "trace files end in .csv or .npz")
    source, preset = resolve_preset(args)
    check_size(size_label(f"run {source}", preset),
               weighted_steps(preset, run_steps(preset.scenario.duration_s, preset.sim.dt_s)),
               int(args.max_steps), SINGLE_STEPS_PER_S)
    # No trace is kept in memory: the metrics are online and --out streams the rows to disk.
    rows = 0
    if args.out is not None:
        with writing("--out", args.out), TraceWriter(args.out) as writer:
            metrics = Simulation(preset, record=False, sink=writer.write).run().metrics
        rows = writer.rows
    else:
        metrics = Simulation(preset, record=False).run().metrics
    if args.json:
        # "steps" is kept for scripts that read it: it counts camera frames, as "frames" does.
        print(json.dumps({"preset": source, "measure": preset.camera.measure,
                          "frames": metrics.steps,
                          "integration_steps": metrics.steps * preset.steps_per_frame,
                          **metrics.to_dict()}, indent=2))
    else:
        print(f"preset: {source}")
        print(format_metrics(metrics, preset))
        if metrics.events:
            print(format_events(metrics))
        if args.out is not None:
            print(f"trace: {args.out} ({rows} rows)")
    return 1 if metrics.diverged or metrics.status == "lost" else 0


def _validation_targets(specs: Sequence[str], presets_dir: Path) -> list[str]:
    """The named presets, or every built-in (by name) and every file in the user presets folder.

    The folder's entries are not opened here: a FIFO or a directory named x.toml is refused, without
    blocking, when it is loaded.
    """
    if specs:
        return list(specs)
    return ([f"builtin:{name}" for name in presets.builtin_names()]
            + [str(path) for path in presets.list_folder(presets_dir)])


def cmd_validate(args: argparse.Namespace) -> int:
    """Run each preset and check it against its own [expect] table."""
    presets_dir = Path(args.presets_dir) if args.presets_dir else default_presets_dir()
    refused = path_refusal("--presets-dir", presets_dir)
    if refused:
        print(f"handeye-dashboard: {refused}", file=sys.stderr)
        return 2
    invalid = failed = 0
    rows: list[tuple[str, ...]] = []
    for spec in _validation_targets(args.presets, presets_dir):
        try:
            source, preset = presets.resolve(spec, presets_dir)
        except presets.PresetError as exc:
            invalid += 1
            print_problems(cli_lines(exc))
            rows.append((spec, "INVALID", "", "", ""))
            continue
        metrics = Simulation(preset, record=False).run().metrics
        checks = check_expect(metrics, preset.expect)
        ok = all(c.ok for c in checks)
        failed += not ok
        detail = "; ".join(f"{c.name} {_fmt(c.value)} {'<=' if c.ok else '>'} {_fmt(c.limit)}"
                           for c in checks if c.name not in ("diverges", "lost"))
        status = metrics.status + (f" at {metrics.diverged_at_s:.2f} s" if metrics.diverged else
                                   f" at {metrics.lost_at_s:.2f} s" if metrics.status == "lost"
                                   else "")
        if metrics.status == "lost":
            detail = f"marker lost: {metrics.lost_reason}" + (f"; {detail}" if detail else "")
        steady_why = no_steady_window(metrics, preset)
        if steady_why is not None:
            detail = steady_why + (f"; {detail}" if detail else "")
        rows.append((source, "PASS" if ok else "FAIL", status, _fmt(metrics.catch_up_s),
                     _fmt(metrics.steady_rms_px), detail))
    header = ("preset", "result", "status", "catch-up s", "steady RMS x / y px", "expect")
    widths = [max(len(r[i]) if i < len(r) else 0 for r in [header, *rows]) for i in range(len(header))]
    for row in [header, *rows]:
        print("  ".join(cell.ljust(w) for cell, w in zip(row, widths)).rstrip())
    print(f"{len(rows) - invalid - failed} passed, {failed + invalid} failed")
    return 2 if invalid else (1 if failed else 0)


def cmd_schema(args: argparse.Namespace) -> int:
    """Print (or write) the JSON Schema of a preset file."""
    text = json.dumps(Preset.model_json_schema(), indent=2)
    if args.out:
        check_output("--out", args.out)
        with writing("--out", args.out):
            presets.atomic_write_text(args.out, text + "\n")
    else:
        print(text)
    return 0


def add_run_arguments(run: argparse.ArgumentParser) -> None:
    """Arguments of `run`."""
    add_preset_arguments(run, shortcuts=True,
                         set_help="override any preset key by its dotted path, e.g. "
                                  "controller.x.k0=80")
    run.add_argument("--out", help="write the trace, one row per camera frame (.csv or .npz; "
                                   ".npz keeps every float exactly)")
    run.add_argument("--json", action="store_true", help="print the metrics as JSON")
    run.add_argument("--max-steps", type=number(gt=0), default=MAX_RUN_STEPS, metavar="N",
                     help="refuse a run of more integration steps (scenario.duration_s / "
                          "sim.dt_s) than this (default: %(default).0e)")


def add_validate_arguments(val: argparse.ArgumentParser) -> None:
    """Arguments of `validate`."""
    val.add_argument("presets", nargs="*",
                     help="preset files or names (default: every built-in and every preset file "
                          "in the user presets folder)")
    val.add_argument("--presets-dir", default=None,
                     help="the user presets folder (default: $XDG_DATA_HOME/handeye/presets, "
                          "i.e. ~/.local/share/handeye/presets)")


def add_schema_arguments(schema: argparse.ArgumentParser) -> None:
    """Arguments of `schema`."""
    schema.add_argument("--out", help="write it to this file instead")


def command_functions(name: str) -> tuple[Any, Any]:
    """(add-arguments function, command function) of subcommand ``name``, importing its module."""
    module, add, run, _ = COMMANDS[name]
    mod = importlib.import_module(module)
    return getattr(mod, add), getattr(mod, run)


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The argument parser of every subcommand (one add_*_arguments function each).

    ``only``: give just that subcommand its arguments (the others stay listed by ``--help``), so
    parsing one command imports only its module.
    """
    parser = Parser(
        prog="handeye-dashboard",
        description="Tune the ADRC of calibration-free hand-eye coordination. Without a "
                    "subcommand, serves the dashboard.")
    sub = parser.add_subparsers(dest="command", parser_class=Parser)
    for name, (_, _, _, help_line) in COMMANDS.items():
        command = sub.add_parser(name, help=help_line)
        if only is None or name == only:
            command_functions(name)[0](command)
    return parser


#: Options whose value may start with a minus (``--yaw -40:40:9``), which argparse would
#: otherwise take for an option.
SIGNED_RANGE_OPTIONS = ("--yaw", "--pitch", "--distance-mm")


def _join_signed_ranges(argv: list[str]) -> list[str]:
    out: list[str] = []
    i = 0
    while i < len(argv):
        a = argv[i]
        if a in SIGNED_RANGE_OPTIONS and i + 1 < len(argv) and argv[i + 1][:1] == "-" \
                and argv[i + 1][1:2].isdigit():
            out.append(f"{a}={argv[i + 1]}")
            i += 2
            continue
        out.append(a)
        i += 1
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of `handeye-dashboard`."""
    argv = _join_signed_ranges(list(sys.argv[1:] if argv is None else argv))
    if not argv or (argv[0] not in SUBCOMMANDS and argv[0] not in ("-h", "--help")):
        argv.insert(0, "serve")
    try:
        args = build_parser(only=argv[0] if argv[0] in COMMANDS else None).parse_args(argv)
    except SystemExit as exc:  # --help (0) or a bad argument (2, its line already printed)
        return exc.code if isinstance(exc.code, int) else 2
    try:
        return command_functions(args.command)[1](args)
    except (presets.PresetError, UsageError, OutputError) as exc:
        print_problems(cli_lines(exc))
        return 2
    except ClusterError as exc:
        print(f"handeye-dashboard: {exc}", file=sys.stderr)
        return 2
    except ExecutorLost as exc:  # lost before anything finished (else the command wrote it)
        print(f"handeye-dashboard: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("handeye-dashboard: stopped (Ctrl-C)", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
