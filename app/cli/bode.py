"""`handeye-dashboard bode PRESET`: the closed loop's frequency response (handeye_core.frequency).

    handeye-dashboard bode PRESET --input reference|disturbance [--axis x|y]
        [--amplitude-px A ... | --amplitude-mm-s A ...] [--freqs F0:F1:N] [--settle-s S]
        [--periods P] [--noise] [--both-observers] [--json] [--out DIR] [--set KEY=VALUE ...]

Every (amplitude, frequency) is one run of the batch engine, all of them one batch. The reference
input's gain is px/px; the disturbance input (a velocity sine on the hand) has amplitudes in mm/s
and a gain in px per mm/s. Prints one line per frequency (or the JSON with --json); --out DIR
writes bode.png, bode.svg and bode.json. --both-observers (LADRC): the same measurement with the
euler and the zoh observer, side by side.
Bad input (a frequency above a quarter of the frame rate, a bad amplitude, a job over its size
limits) is one line and exit 2, before anything runs.
"""

from __future__ import annotations

import argparse
import json
import math
from typing import get_args

from handeye_core.errors import PresetError
from handeye_core.files import atomic_write_text, check_output_folder
from handeye_core.frequency import (AXES, GAIN_UNITS, INPUTS, UNITS, BodeRequest, BodeResult,
                                    bode, check_request, default_freqs, parse_freqs)
from handeye_core.limits import MAX_JOB_STEPS
from handeye_core.laws.ladrc import LadrcParams
from handeye_core.params import Preset
from handeye_core.sweep import with_values

from app.cli.args import number, writing
from app.cli.scaffold import add_preset_arguments, resolve_preset


#: The LADRC observer's discretisations (controller.ladrc.discretisation).
DISCRETISATIONS: tuple[str, ...] = get_args(LadrcParams.model_fields["discretisation"].annotation)


def add_bode_arguments(p: argparse.ArgumentParser) -> None:
    """Arguments of `bode`."""
    add_preset_arguments(p)
    p.add_argument("--input", required=True, choices=INPUTS,
                   help="reference: the target moves on a sine; disturbance: a sine on the "
                        "hand's velocity")
    p.add_argument("--axis", choices=AXES, default="x", help="the image axis driven and measured")
    p.add_argument("--amplitude-px", type=number(gt=0), nargs="+", metavar="A",
                   help="--input reference: the target sine's amplitudes, px (one curve each; "
                        "default 5)")
    p.add_argument("--amplitude-mm-s", type=number(gt=0), nargs="+", metavar="A",
                   help="--input disturbance: the velocity sine's amplitudes, mm/s (one curve "
                        "each; default 5)")
    p.add_argument("--both-observers", action="store_true",
                   help="LADRC: measure with controller.ladrc.discretisation = euler and zoh, "
                        "side by side (one plot with --out; the JSON's 'observers')")
    p.add_argument("--freqs", metavar="F0:F1:N",
                   help="N frequencies from F0 to F1 Hz, geometric (default 16 from 0.1 Hz to a "
                        "quarter of the frame rate)")
    p.add_argument("--settle-s", type=number(ge=0), default=3.0, metavar="S",
                   help="time left to settle before the analysed periods (default 3 s)")
    p.add_argument("--periods", type=number(int, ge=1, le=1000), default=4, metavar="P",
                   help="whole periods analysed per frequency (default 4)")
    p.add_argument("--noise", action="store_true",
                   help="keep the preset's image noise (default: off, noise.sigma_px = 0)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--out", metavar="DIR", help="write bode.png, bode.svg and bode.json here")
    p.add_argument("--max-steps", type=number(float, gt=0), default=MAX_JOB_STEPS, metavar="N",
                   help="refuse jobs of more integration steps (default %(default).3g)")


def _fmt(v: float | None, spec: str) -> str:
    return "—" if v is None or not math.isfinite(v) else format(v, spec)


def _amplitudes(args: argparse.Namespace) -> tuple[float, ...]:
    """The amplitudes of the input's unit; the other input's flag is refused."""
    mine, other = (("amplitude_px", "amplitude_mm_s") if args.input == "reference"
                   else ("amplitude_mm_s", "amplitude_px"))
    if getattr(args, other) is not None:
        raise PresetError([f"--{other.replace('_', '-')} is for --input "
                           f"{'disturbance' if args.input == 'reference' else 'reference'}; "
                           f"--input {args.input} takes --{mine.replace('_', '-')}"])
    return tuple(getattr(args, mine) or [5.0])


def _print(source: str, base: Preset, result: BodeResult, label: str = "") -> None:
    req = result.request
    unit = UNITS[req.input].replace("_", "/")
    print(f"bode {source}{label}: {req.input} -> image {req.axis}, {base.controller.kind}, "
          f"frame period {base.frame_dt_s:g} s, gain in dB re 1 {GAIN_UNITS[req.input]}")
    for c in result.measured:
        print(f"amplitude {c.amplitude:g} {unit}:  f (Hz)  gain (dB)  phase (deg)  distortion")
        for f, g, ph, d in zip(c.freqs_hz, c.gain_db, c.phase_deg, c.distortion):
            print(f"  {f:10.4g}  {_fmt(g, '9.3f')}  {_fmt(ph, '10.2f')}  {_fmt(d, '9.2e')}")
    if result.analytic is not None:
        m = result.margins or {}
        print(f"analytic LTI loop: gain margin {_fmt(m.get('gain_margin_db'), '.1f')} dB, "
              f"phase margin {_fmt(m.get('phase_margin_deg'), '.1f')} deg at "
              f"{_fmt(m.get('gain_crossover_hz'), '.3g')} Hz; worst gap to the smallest "
              f"amplitude {_fmt(result.max_gain_gap_db, '.3g')} dB, "
              f"{_fmt(result.max_phase_gap_deg, '.3g')} deg")


def cmd_bode(args: argparse.Namespace) -> int:
    """Measure and print (or write) the frequency response."""
    out = check_output_folder("--out", args.out) if args.out else None
    source, base = resolve_preset(args)
    freqs = parse_freqs(args.freqs) if args.freqs else default_freqs(base)
    req = BodeRequest(args.input, args.axis, _amplitudes(args), freqs, args.settle_s,
                      int(args.periods), args.noise)
    if args.both_observers and base.controller.kind != "ladrc":
        raise PresetError([f"{source}: --both-observers is for a LADRC preset (controller.kind "
                           f"is {base.controller.kind!r})"])
    cases = ([(f"-{d}", with_values(base, {"controller.ladrc.discretisation": d}, source))
              for d in DISCRETISATIONS] if args.both_observers else [("", base)])
    for _, preset in cases:  # every case checked before anything runs
        check_request(preset, req, source, args.max_steps / len(cases))
    results = [(label, bode(preset, req, source)) for label, preset in cases]
    head = {"preset": source, "kind": base.controller.kind, "frame_period_s": base.frame_dt_s}
    if args.both_observers:
        data = {**head, "observers": {label[1:]: r.to_dict() for label, r in results}}
    else:
        data = {**head, **results[0][1].to_dict()}
    text = json.dumps(data, indent=2, allow_nan=False)
    if args.json:
        print(text)
    else:
        for label, r in results:
            _print(source, base, r, f" ({label[1:]} observer)" if label else "")
    if out is not None:
        from app.report.bode_figure import bode_figure

        with writing("--out", out / "bode.json"):
            atomic_write_text(out / "bode.json", text + "\n")
        title = f"{source}: {req.input} -> image {req.axis}"
        with writing("--out", out / "bode.png"):
            if args.both_observers:  # one plot, the two observers side by side
                paths = bode_figure([(label[1:], r) for label, r in results], out, "bode",
                                    title=f"{title}, euler vs zoh observer")
            else:
                paths = bode_figure(results[0][1], out, "bode", title=title)
        if not args.json:
            for p in [out / "bode.json", *paths]:
                print(f"wrote {p}")
    return 0
