"""The `margins` subcommand: how far a preset is from failing, one knob at a time.

    handeye-dashboard margins PRESET [--json] [--band-px B] [--set KEY=VALUE ...]
        [--only NAME,...] [--candidates K] [--directions N] [--max-steps N]

Each margin (handeye_core/margins.py) is found by a k-section of its grid, every round one batch
of the compiled kernel. A run holds when it finishes, catches up and its worse-axis steady RMS is
<= B px. Prints one line per margin (the value, the first failing value and why it fails, the
grid's resolution), or with --json the margins by name with their details; then the stability
certificate's Ĵ factor range beside the measured one (handeye_core/certificate.py: the ADRC's
sector LMI over |e| <= E, the LADRC's exact linear check; JSON "certificate"), and for the LADRC
the margins of both observer discretisations side by side (JSON "discretisations"). Exit codes:
0 done;
2 bad input, a job over --max-steps, or a preset that does not hold the rule itself (one line,
before the search runs); 130 stopped by Ctrl-C (the brackets reached so far are printed).
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from handeye_core.certificate import DISCRETISATIONS, certify, check_e
from handeye_core.limits import MAX_JOB_STEPS
from handeye_core.margins import (DEFAULT_BAND_PX, DEFAULT_CANDIDATES, DEFAULT_DIRECTIONS, NAMES,
                                  Margin, MarginResult, MarginSpec, check, search)
from handeye_core.params import Preset
from handeye_core.sweep import with_values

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
    p.add_argument("--certificate-e-px", type=float, default=None, metavar="E",
                   help="the error range |e| <= E px over which the ADRC's stability "
                        "certificate bounds fal() in a sector (default: the band B)")
    p.add_argument("--no-certificate", action="store_true",
                   help="skip the stability certificate (the ADRC's LMI takes seconds)")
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


def certificate_line(cert: dict[str, Any], measured: Any) -> str:
    """The certificate in one line, beside the measured Ĵ factor range."""
    meas = f"measured {_fmt(measured)}" if measured is not None else "not measured"
    if cert["kind"] == "none" or cert["jhat_factor"] is None:
        return f"{'certificate':<22} none ({cert['reason']}); {meas}"
    e = f"E = {cert['e_px']:g} px, " if cert["e_px"] is not None else ""
    reach = (f"; a start at rest within {cert['reach_px']:.3g} px converges"
             if cert.get("reach_px") is not None else "")
    return (f"{'certificate':<22} Ĵ factor {_fmt(cert['jhat_factor'])} ({e}{cert['kind']}: "
            f"{cert['claim']}){reach}; {meas}; {cert['solves']} solves, "
            f"{cert['elapsed_s']:.1f} s")


def print_result(source: str, kind: str, result: MarginResult) -> None:
    b = result.base
    print(f"margins of {source} ({kind}): a run holds when it finishes, catches up and its "
          f"worse-axis steady RMS is <= {result.spec.band_px:g} px; the preset itself: catch-up "
          f"{_fmt(b.catch_up_s)} s, steady RMS {_fmt(b.rms_px)} px")
    for m in result.margins.values():
        print(margin_line(m))


def with_discretisation(preset: Preset, value: str) -> Preset:
    """``preset`` with its LADRC observer stepped by ``value`` ("euler" or "zoh")."""
    return with_values(preset, {"controller.ladrc.discretisation": value}, "margins")


def compare_line(own: str, results: dict[str, MarginResult]) -> list[str]:
    """The LADRC's margins of both observers side by side, one line per margin."""
    names = list(results[own].margins)
    order = [own] + [d for d in results if d != own]
    out = [f"{'LADRC observer':<22} " + "".join(f"{d + (' (preset)' if d == own else ''):<26}"
                                            for d in order)]
    for n in names:
        out.append(f"{n:<22} " + "".join(f"{_fmt(results[d].margins[n].value):<26}"
                                         for d in order))
    return out


def cmd_margins(args: argparse.Namespace) -> int:
    """Run `margins`; the exit code (bad input raises PresetError, reported by main)."""
    source, preset = resolve_preset(args)
    e_px = float(args.band_px if args.certificate_e_px is None else args.certificate_e_px)
    if not args.no_certificate:
        check_e(e_px)
    only = tuple(n.strip() for n in str(args.only).split(",") if n.strip())
    spec = MarginSpec(args.band_px, int(args.candidates), int(args.directions), only)
    runs, steps = check(preset, spec, args.max_steps, source)  # counted, weighted, before any run
    if preset.controller.kind == "ladrc":  # both observers are searched
        runs, steps = runs * len(DISCRETISATIONS), steps * len(DISCRETISATIONS)
    check_size(size_label(f"margins {source} ({runs} runs at most)", preset), steps,
               int(args.max_steps), BATCH_STEPS_PER_S)
    with ctrl_c_flag() as interrupted:
        job = LongJob(None, interrupted)
        progress = job.progress(lambda f: f"{progress_bar(f)} {int(round(100 * f))} % of "
                                          f"{runs} runs at most  {job.elapsed_s:6.1f} s")
        result = search(preset, spec, source, args.max_steps, progress)
        both: dict[str, MarginResult] = {}
        if preset.controller.kind == "ladrc" and not result.stopped:
            own = preset.controller.ladrc.discretisation
            both[own] = result
            for d in DISCRETISATIONS:
                if d != own:
                    both[d] = search(with_discretisation(preset, d), spec, source,
                                     args.max_steps, progress)
    print(f"\r{progress_bar(1.0)} {result.runs} runs in {result.rounds} rounds, "
          f"{result.elapsed_s:.1f} s" + (" (stopped: brackets so far)" if result.stopped else ""),
          file=sys.stderr)
    cert = None
    if not args.no_certificate and not result.stopped:
        cert = certify(preset, e_px).to_dict()
    measured = result.margins["jhat_factor"].value if "jhat_factor" in result.margins else None
    if args.json:
        out: dict[str, Any] = {"preset": source, "controller": preset.controller.kind,
                               **result.to_dict()}
        if cert is not None:
            out["certificate"] = cert
        if both:
            out["discretisations"] = {d: {"discretisation": d, **r.to_dict()}
                                      for d, r in both.items()}
        print(json.dumps(out, indent=2, default=float))
    else:
        print_result(source, preset.controller.kind, result)
        if cert is not None:
            print(certificate_line(cert, measured))
        if both:
            print("\n".join(compare_line(preset.controller.ladrc.discretisation, both)))
    stopped = result.stopped or any(r.stopped for r in both.values())
    return 130 if stopped else 0
