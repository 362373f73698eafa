"""What the stability certificate costs and how conservative it is, per shipped preset.

    python benchmarks/bench_certificate.py [--e-px 5] [--small-e-px 0.1] [--preset NAME ...]
        [--largest-e]

For every preset (default: every shipped ADRC and LADRC preset) prints: the certificate's Ĵ
factor range at E = --e-px (the margins' default: the band, 5 px) with its wall time and the
number of LMIs solved; the same at E = --small-e-px; the range where the loop with every fal()
on its linear-zone slope is stable (eigenvalues: what an exact LMI would certify as E -> 0); and
with --largest-e the largest E certified at the preset's own gains. Quote ``uptime``'s load beside
the figures: the machine is shared and SCS's time grows with it.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def linear_range(preset, e_px: float):
    """The Ĵ factor range (margins' grid, bisection) where the linearised loop is stable."""
    import numpy as np

    from handeye_core import certificate as C

    def ok(f: float) -> bool:
        m = C.adrc_model(preset, e_px, f)
        return bool(np.max(np.abs(np.linalg.eigvals(C.linear_map(m, m.k2)))) < 1.0)

    g = preset.controller
    lo_n, hi_n = C._grid(preset, max(abs(g.x.j_hat), abs(g.y.j_hat)))
    return C._range(preset, "linear", "", e_px, ok, lo_n, hi_n, time.perf_counter(), None)


def main() -> int:
    import warnings

    from handeye_core import certificate as C
    from handeye_core.presets import builtin_names, load_builtin

    warnings.simplefilter("ignore")  # SCS's "solution may be inaccurate": checked in numpy
    ap = argparse.ArgumentParser()
    ap.add_argument("--e-px", type=float, default=5.0)
    ap.add_argument("--small-e-px", type=float, default=0.1)
    ap.add_argument("--preset", nargs="*", default=None)
    ap.add_argument("--largest-e", action="store_true")
    args = ap.parse_args()
    names = args.preset or [n for n in builtin_names()
                            if load_builtin(n).controller.kind in ("adrc", "ladrc")]
    print(f"load: {os.getloadavg()[0]:.1f}")
    for name in names:
        p = load_builtin(name)
        for e in (args.e_px, args.small_e_px):
            t0 = time.perf_counter()
            c = C.certify(p, e)
            got = c.jhat_factor if c.jhat_factor is not None else f"none ({c.reason[:90]})"
            print(f"{name:<26} E = {e:<5g} {c.kind:<6} {str(got):<40} reach "
                  f"{c.reach_px if c.reach_px is None else f'{c.reach_px:.3g} px'}  "
                  f"{c.solves} solves {time.perf_counter() - t0:6.1f} s", flush=True)
            if c.kind != "lmi":
                break
        if p.controller.kind == "adrc":
            lin = linear_range(p, args.small_e_px)
            print(f"{name:<26} linearised loop stable for Ĵ factor "
                  f"{lin.jhat_factor if lin.jhat_factor else 'none (unstable at 1)'}", flush=True)
            if args.largest_e:
                t0 = time.perf_counter()
                print(f"{name:<26} largest E certified at its own gains: "
                      f"{C.largest_e(p)} px ({time.perf_counter() - t0:.1f} s)", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
