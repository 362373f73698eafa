"""The `handeye-dashboard` command: serve the dashboard (default), run, validate, schema.

Exit codes: 0 success; 1 a preset failed its [expect] (validate) or a run diverged (run);
2 bad input (invalid preset, unknown name, bad --set), reported one line per problem.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from handeye_core import presets
from handeye_core.metrics import Metrics, check_expect
from handeye_core.params import Preset
from handeye_core.sim import Simulation
from handeye_core.trace import TraceWriter

from app.cli.batch import add_sweep_arguments, add_tune_arguments, run_sweep, run_tune
from app.cli.report import add_replay_arguments, add_report_arguments, cmd_replay, cmd_report
from app.cli.serve import add_serve_arguments, serve
from app.runtime.paths import default_presets_dir

SUBCOMMANDS = ("serve", "run", "validate", "schema", "sweep", "tune", "report", "replay")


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


def format_metrics(m: Metrics) -> str:
    """Human-readable metrics, one per line."""
    rows = [
        ("status", m.status + (f" at t = {m.diverged_at_s:.3f} s: {m.diverge_reason}" if m.diverged else "")),
        ("simulated", f"{m.duration_s:.3f} s in {m.steps} steps"),
        ("catch-up time (s)", _fmt(m.catch_up_s)),
        ("steady RMS error x / y (px)", _fmt(m.steady_rms_px)),
        ("steady max error x / y (px)", _fmt(m.steady_max_px)),
        ("reach time (s)", _fmt(m.reach_s)),
        ("final error (px)", _fmt(m.final_error_px)),
        ("effort RMS u_x / u_y (mm/s)", _fmt(m.effort_rms_mm_s)),
        ("effort max u_x / u_y (mm/s)", _fmt(m.effort_max_mm_s)),
        ("chatter u_x / u_y (mm/s^2)", _fmt(m.chatter_mm_s2)),
    ]
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{width}}  {v}" for k, v in rows)


def _overrides(args: argparse.Namespace) -> dict[str, Any]:
    out = presets.parse_set_args(args.set or [])
    if getattr(args, "duration", None) is not None:
        out["scenario.duration_s"] = args.duration
    if getattr(args, "seed", None) is not None:
        out["noise.seed"] = args.seed
    return out


def cmd_run(args: argparse.Namespace) -> int:
    """Run one preset headless and print its metrics (and write its trace)."""
    if args.out is not None and Path(args.out).suffix not in (".csv", ".npz"):
        print(f"--out {args.out}: trace files end in .csv or .npz", file=sys.stderr)
        return 2
    source, preset = presets.resolve(args.preset, args.presets_dir, _overrides(args))
    # No trace is kept in memory: the metrics are online and --out streams the rows to disk.
    rows = 0
    if args.out is not None:
        with TraceWriter(args.out) as writer:
            metrics = Simulation(preset, record=False, sink=writer.write).run().metrics
        rows = writer.rows
    else:
        metrics = Simulation(preset, record=False).run().metrics
    if args.json:
        print(json.dumps({"preset": source, **metrics.to_dict()}, indent=2))
    else:
        print(f"preset: {source}")
        print(format_metrics(metrics))
        if args.out is not None:
            print(f"trace: {args.out} ({rows} rows)")
    return 1 if metrics.diverged else 0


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
    invalid = failed = 0
    rows: list[tuple[str, ...]] = []
    for spec in _validation_targets(args.presets, presets_dir):
        try:
            source, preset = presets.resolve(spec, presets_dir)
        except presets.PresetError as exc:
            invalid += 1
            for line in exc.problems:
                print(line, file=sys.stderr)
            rows.append((spec, "INVALID", "", "", ""))
            continue
        metrics = Simulation(preset, record=False).run().metrics
        checks = check_expect(metrics, preset.expect)
        ok = all(c.ok for c in checks)
        failed += not ok
        detail = "; ".join(f"{c.name} {_fmt(c.value)} {'<=' if c.ok else '>'} {_fmt(c.limit)}"
                           for c in checks if c.name != "diverges")
        status = metrics.status + (f" at {metrics.diverged_at_s:.2f} s" if metrics.diverged else "")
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
        presets.atomic_write_text(args.out, text + "\n")
    else:
        print(text)
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every subcommand."""
    parser = argparse.ArgumentParser(
        prog="handeye-dashboard",
        description="Tune the ADRC of calibration-free hand-eye coordination. Without a "
                    "subcommand, serves the dashboard.")
    sub = parser.add_subparsers(dest="command")

    add_serve_arguments(sub.add_parser("serve", help="start the browser dashboard (the default)"))

    run = sub.add_parser("run", help="run a preset headless and print its metrics")
    run.add_argument("preset", help="a preset file or a built-in name")
    run.add_argument("--duration", type=float, help="override scenario.duration_s (s)")
    run.add_argument("--seed", type=int, help="override noise.seed")
    run.add_argument("--set", action="append", metavar="KEY=VALUE",
                     help="override any preset key by its dotted path, e.g. controller.x.k0=80")
    run.add_argument("--out", help="write the trace, one row per controller step (.csv or .npz)")
    run.add_argument("--json", action="store_true", help="print the metrics as JSON")
    run.add_argument("--presets-dir", help="folder searched for preset names before the built-ins")

    val = sub.add_parser("validate", help="check presets against their own [expect] tables")
    val.add_argument("presets", nargs="*",
                     help="preset files or names (default: every built-in and every preset file "
                          "in the user presets folder)")
    val.add_argument("--presets-dir", default=None,
                     help="the user presets folder (default: $XDG_DATA_HOME/handeye/presets, "
                          "i.e. ~/.local/share/handeye/presets)")

    schema = sub.add_parser("schema", help="print the JSON Schema of preset files")
    schema.add_argument("--out", help="write it to this file instead")

    add_sweep_arguments(sub.add_parser("sweep", help="run a grid of parameter sets"))
    add_tune_arguments(sub.add_parser("tune", help="auto-tune gains by differential evolution"))
    add_report_arguments(sub.add_parser(
        "report", help="the paper's figures (PNG, SVG), metrics.csv and index.html of presets"))
    add_replay_arguments(sub.add_parser(
        "replay", help="re-run a tuning session exactly (trace, figures, 3D recording)"))
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of `handeye-dashboard`."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or (argv[0] not in SUBCOMMANDS and argv[0] not in ("-h", "--help")):
        argv.insert(0, "serve")
    args = build_parser().parse_args(argv)
    commands = {"run": cmd_run, "validate": cmd_validate, "schema": cmd_schema,
                "report": cmd_report, "replay": cmd_replay}
    try:
        if args.command == "serve":
            return serve(args)
        if args.command in ("sweep", "tune"):
            return run_sweep(args) if args.command == "sweep" else run_tune(args)
        return commands[args.command](args)
    except presets.PresetError as exc:
        for line in exc.problems:
            print(line, file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
