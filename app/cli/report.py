"""`handeye-dashboard report` (figures of presets) and `replay` (re-run a tuning session)."""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

from handeye_core import frequency, margins, presets
from handeye_core import session as ses
from handeye_core.limits import (MAX_JOB_STEPS, MAX_RECORDED_STEPS, SINGLE_STEPS_PER_S,
                                 check_steps, run_steps)
from handeye_core.metrics import compute_metrics
from handeye_core.sim import RUNNING
from handeye_core.trace import Trace

from app.cli.args import check_output, check_output_folder, number, writing
from app.cli.problems import cli_lines
from app.cli.scaffold import add_preset_arguments, overrides, resolve_presets
from app.report.paper import FIG5_HAND, section41_rows, section42_rows
from app.report.writer import Group, Run, run_preset, write_report

PAPER_PRESETS = (("paper-simulation", "Section 4.1 simulation (paper-simulation)", "sec41_"),
                 ("paper-experiment", "Section 4.2 experiment (paper-experiment)", "sec42_"))
_NO_MATPLOTLIB = 'report: matplotlib is not installed; install the extra: pip install -e ".[report]"'


def add_report_arguments(p: argparse.ArgumentParser) -> None:
    add_preset_arguments(p, many="*", shortcuts=True,
                         what="preset files or built-in names, overlaid in one set of figures",
                         set_help="override a key of every preset (and of the paper presets)")
    p.add_argument("--out", required=True, help="the report folder (created)")
    p.add_argument("--paper", action="store_true",
                   help="the shipped paper presets, with the paper's published values beside")
    p.add_argument("--max-steps", type=number(gt=0), default=MAX_RECORDED_STEPS, metavar="N",
                   help="refuse a preset of more integration steps than this: a report keeps "
                        "every row of every run in memory (default: %(default).0e)")
    p.add_argument("--bode", action="store_true",
                   help="also measure each preset's frequency response (the defaults of `bode`, "
                        "for the reference and the disturbance input) and draw its Bode plots")
    p.add_argument("--margins", action="store_true",
                   help="also measure each preset's margins of the nonlinear loop (the defaults "
                        "of `margins`) and show them beside its metrics")


def _matplotlib_missing() -> bool:
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        print(_NO_MATPLOTLIB, file=sys.stderr)
        return True
    return False


def _report_jobs(args: argparse.Namespace):
    """Every preset of the report, resolved and size-checked before the first one runs:
    (paper jobs, preset jobs) as (name, label, source, preset)."""
    over = overrides(args)
    paper = []
    if args.paper:
        for name, _title, _prefix in PAPER_PRESETS:
            source, preset = presets.resolve(name, None, over)
            paper.append((name, name, source, preset))
    mine = [(name, name, source, preset) for name, source, preset in resolve_presets(args)]
    for _, label, source, preset in paper + mine:  # every row is kept in memory for the figures
        check_steps(f"report {source}", run_steps(preset.scenario.duration_s, preset.sim.dt_s),
                    args.max_steps, SINGLE_STEPS_PER_S)
        if getattr(args, "margins", False):
            margins.check(preset, margins.MarginSpec(), MAX_JOB_STEPS, f"report {source}")
        if getattr(args, "bode", False):
            for req in _bode_requests(preset):
                frequency.check_request(preset, req, f"report {source}")
    return paper, mine


def _bode_requests(preset) -> list[frequency.BodeRequest]:
    """The report's frequency responses of a preset: `bode`'s defaults, for each input."""
    freqs = frequency.default_freqs(preset)
    return [frequency.BodeRequest(i, "x", (5.0,), freqs) for i in frequency.INPUTS]


def _margins_of(preset) -> dict:
    """The JSON of a preset's margin search with its stability certificate at E = the band
    (handeye_core/certificate.py), or the one line saying why it has none."""
    from handeye_core.certificate import certify

    try:
        out = margins.search(preset).to_dict()
    except margins.BaseFails as exc:
        return {"problem": "; ".join(exc.problems)}
    out["certificate"] = certify(preset, out["band_px"]).to_dict()
    return out


def cmd_report(args: argparse.Namespace) -> int:
    """Write the figures, metrics.csv and index.html of presets (or of the paper's presets)."""
    if not args.presets and not args.paper:
        print("report: name at least one PRESET, or pass --paper", file=sys.stderr)
        return 2
    if _matplotlib_missing():
        return 2
    paper, mine = _report_jobs(args)
    out = check_output_folder("--out", args.out)
    total, done = len(paper) + len(mine), 0

    def run(label: str, source: str, preset) -> Run:
        nonlocal done
        done += 1
        print(f"\rreport: running {done}/{total}: {label[:60]}", end="", file=sys.stderr,
              flush=True)
        got = run_preset(label, source, preset)
        if getattr(args, "margins", False):
            print(f"\rreport: margins {done}/{total}: {label[:60]}", end="", file=sys.stderr,
                  flush=True)
            got = dataclasses.replace(got, margins=_margins_of(preset))
        if getattr(args, "bode", False):
            print(f"\rreport: bode {done}/{total}: {label[:60]}", end="", file=sys.stderr,
                  flush=True)
            got = dataclasses.replace(got, bode=tuple(frequency.bode(preset, req, source)
                                                      for req in _bode_requests(preset)))
        return got

    groups: list[Group] = []
    by_name = {name: (title, prefix) for name, title, prefix in PAPER_PRESETS}
    for name, label, source, preset in paper:
        title, prefix = by_name[name]
        r = run(label, source, preset)
        rows = section41_rows if name == "paper-simulation" else section42_rows
        groups.append(Group(title, [r], prefix, rows(r.trace, r.metrics),
                            FIG5_HAND if name == "paper-experiment" else {}))
    if mine:
        runs = [run(label, source, preset) for _, label, source, preset in mine]
        groups.append(Group(" vs ".join(r.label for r in runs), runs,
                            "" if not args.paper else "presets_"))
    if total:
        print(file=sys.stderr)
    with writing("--out", out):
        write_report(groups, out, "handeye: the paper's reproduction" if args.paper and not
                     args.presets else "handeye report")
    for g in groups:
        for r in g.runs:
            m = r.metrics
            catch = "-" if m.catch_up_s is None else f"{m.catch_up_s:.2f} s"
            print(f"{r.label}: {m.status}, catch-up {catch}, {m.steps} steps")
    print(f"report: {out / 'index.html'} ({sum(len(g.figures) for g in groups)} figures)")
    return 0


def add_replay_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("session", help="a session TOML file (Presets tab: Download session)")
    p.add_argument("--out", help="write the replayed trace (.npz: one array per column + run)")
    p.add_argument("--report", metavar="DIR", help="write the figures of the session's last run")
    p.add_argument("--viser", metavar="FILE.viser",
                   help="write a 3D recording of the replay (viewable offline, see "
                        "docs/reports-and-sessions.md)")
    p.add_argument("--max-steps", type=number(int, ge=1), default=ses.DEFAULT_MAX_STEPS,
                   help="refuse sessions longer than this many steps (default %(default)s; the "
                        "rows must fit in this machine's memory)")


def metrics_line(m) -> str:
    """One line of a run's metrics (x / y pairs), as `run` and `validate` name them."""
    pair = lambda p: " / ".join("—" if v is None else f"{v:.3g}" for v in p)  # noqa: E731
    if m.diverged:
        return f"metrics (last run): diverged at {m.diverged_at_s:.3f} s ({m.diverge_reason})"
    catch = "—" if m.catch_up_s is None else f"{m.catch_up_s:.3g} s"
    return (f"metrics (last run, {m.status}, {m.duration_s:.3g} s): catch-up {catch}; steady RMS "
            f"{pair(m.steady_rms_px)} px; effort RMS {pair(m.effort_rms_mm_s)} mm/s; chatter "
            f"{pair(m.chatter_mm_s2)} mm/s²")


def cmd_replay(args: argparse.Namespace) -> int:
    """Re-run a session headless; say whether it reproduced the live run's rows exactly."""
    # every output is checked before the session is even read
    if args.out is not None:
        check_output("--out", args.out, (".npz",), "the replayed trace is written as .npz")
    if args.viser is not None:
        check_output("--viser", args.viser, (".viser",), "the file name must end in .viser")
        check_output("--viser", Path(args.viser).with_suffix(".html"))  # its offline viewer
    if args.report is not None:
        if _matplotlib_missing():
            return 2
        check_output_folder("--report", args.report)
    path = Path(args.session)
    try:
        session = ses.load(path)  # the bounded reader: a regular file, size and nesting first
        result = ses.replay(session, max_steps=args.max_steps)
    except ses.SessionError as exc:
        for line in cli_lines(exc):
            print(line, file=sys.stderr)
        return 2
    print(f"session: {path} ({len(session.changes)} changes, {session.steps} steps, "
          f"{int(result.run[-1]) + 1 if len(result.run) else 1} run(s))")
    if session.truncated:
        print(f"note: the recording hit its cap of {ses.MAX_CHANGES} changes and ends at step "
              f"{session.steps}")
    if result.matches is None:
        print("check: the session carries no digest; nothing to compare with")
    else:
        print("check: " + ("the replay reproduces the live run exactly (every row, bit for bit)"
                           if result.matches else "MISMATCH: the replay differs from the live run"))
    if args.out is not None:
        with writing("--out", args.out):
            ses.save_replay(result, args.out)
        print(f"trace: {args.out} ({len(result.rows)} rows)")
    # The last run's metrics, always (not only with --report): what the session achieved.
    last = result.run == (result.run[-1] if len(result.run) else 0)
    rows = result.rows[last]
    status = result.status if result.status != RUNNING else "running"
    trace = Trace(rows)
    metrics = compute_metrics(trace, result.final_preset.metrics, status)
    print(metrics_line(metrics))
    if args.report is not None:
        label = session.name or "session"
        with writing("--report", args.report):
            write_report([Group(f"Session {path.name}: last run", [Run(label, str(path),
                          result.final_preset, trace, metrics)])], Path(args.report),
                         f"handeye session {path.name}")
        print(f"report: {Path(args.report) / 'index.html'}")
    if args.viser is not None:
        from app.gui.recording import record_replay

        with writing("--viser", args.viser):
            size = record_replay(session, result, Path(args.viser))
        print(f"3D recording: {args.viser} ({size / 1e6:.1f} MB); view it offline: "
              f"{Path(args.viser).with_suffix('.html')}")
    return 1 if result.matches is False else 0
