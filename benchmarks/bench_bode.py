"""Timings of `bode`: the measured sweep (one batch of every frequency), the analytic LTI loop
and the ADRC's harmonic balance; with --figure DIR it also writes the docs' figures
(bode-ladrc-euler.png, bode-ladrc-zoh.png: euler and zoh at a 10 ms camera; bode-adrc.png:
paper-simulation at 1, 5 and 20 px; bode-disturbance-ladrc.png: the disturbance input, euler and
zoh side by side at a 10 ms camera; bode-disturbance-adrc.png: paper-simulation's disturbance
input at 1, 5 and 20 mm/s).

Usage: python benchmarks/bench_bode.py [--freqs 16] [--figure docs]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from handeye_core import frequency as F
from handeye_core import presets


def timed(what: str, fn):
    t0 = time.perf_counter()
    out = fn()
    print(f"{what}: {time.perf_counter() - t0:.3f} s")
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--freqs", type=int, default=16)
    ap.add_argument("--figure", metavar="DIR")
    args = ap.parse_args()
    base = presets.load_builtin("ladrc-circle")
    req = F.BodeRequest("reference", "x", (1.0,), F.default_freqs(base, args.freqs))
    timed("warm-up (compile or load the kernel), 1 frequency",
          lambda: F.measure(base, F.BodeRequest("reference", "x", (1.0,), (5.0,), 0.1, 1)))
    timed(f"ladrc-circle measured, {args.freqs} frequencies x 1 amplitude",
          lambda: F.measure(base, req))
    timed("import python-control (once)", lambda: __import__("control"))
    dreq = F.BodeRequest("disturbance", "x", (1.0,), F.default_freqs(base, args.freqs))
    timed(f"ladrc-circle disturbance input measured, {args.freqs} frequencies x 1 amplitude",
          lambda: F.measure(base, dreq))
    timed("ladrc-circle disturbance input analytic curve",
          lambda: F.analytic_curve(base, "x", dreq.freqs_hz, "disturbance"))
    timed("ladrc-circle analytic loop, curve + margins",
          lambda: (F.analytic_curve(base, "x", req.freqs_hz), F.ladrc_margins(base, "x")))
    adrc = presets.load_builtin("paper-simulation")
    req3 = F.BodeRequest("reference", "x", (1.0, 5.0, 20.0), F.default_freqs(adrc, args.freqs))
    timed(f"paper-simulation measured, {args.freqs} frequencies x 3 amplitudes",
          lambda: F.measure(adrc, req3))
    timed("paper-simulation harmonic balance (141 amplitudes)",
          lambda: F.adrc_chatter_prediction(adrc, "x"))
    if args.figure:
        from app.report.bode_figure import bode_figure

        out = Path(args.figure)
        out.mkdir(parents=True, exist_ok=True)
        for disc in ("euler", "zoh"):
            p = presets.load_builtin("ladrc-circle", overrides={
                "controller.ladrc.discretisation": disc, "camera.frame_period_s": 0.01})
            r = F.bode(p, F.BodeRequest("reference", "x", (1.0,), F.default_freqs(p, 12)))
            bode_figure(r, out, f"bode-ladrc-{disc}", f"ladrc-circle, 10 ms camera, {disc}")
        r = F.bode(adrc, req3)
        bode_figure(r, out, "bode-adrc", "paper-simulation (ADRC), reference -> image x")
        both = []
        for disc in ("euler", "zoh"):
            p = presets.load_builtin("ladrc-circle", overrides={
                "controller.ladrc.discretisation": disc, "camera.frame_period_s": 0.01})
            req = F.BodeRequest("disturbance", "x", (1.0,), F.default_freqs(p, 12))
            both.append((disc, F.bode(p, req)))
            print(f"disturbance, {disc} at 10 ms: worst gap {both[-1][1].max_gain_gap_db:.2g} dB, "
                  f"{both[-1][1].max_phase_gap_deg:.2g} deg")
        bode_figure(both, out, "bode-disturbance-ladrc",
                    "ladrc-circle, 10 ms camera: disturbance -> image x, euler vs zoh")
        r = F.bode(adrc, F.BodeRequest("disturbance", "x", (1.0, 5.0, 20.0),
                                       F.default_freqs(adrc, args.freqs)))
        bode_figure(r, out, "bode-disturbance-adrc",
                    "paper-simulation (ADRC), disturbance -> image x")


if __name__ == "__main__":
    main()
