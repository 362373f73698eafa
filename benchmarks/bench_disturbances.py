"""Disturbance rejection: the shipped `disturbances` preset's events under four laws.

Runs the preset (paper-simulation's circle with six [[disturbance]] events) with the ADRC, the
LADRC, the calibrated IBVS and the Broyden IBVS (controller.kind; each law's gains are in the
preset), as one batch, and prints per law and per event the peak image error |e| (px), the
recovery time until |e| stays under metrics.band_px (s; "-": not within the event's window) and
the integral of |e| (px s). It also times the kernel on the preset with its events and without
them (us per camera frame, best of --repeat), and with --figure FILE draws |e| of the four laws
against time with the events marked (PNG; needs the report extra, matplotlib).

Usage: python benchmarks/bench_disturbances.py [--repeat 3] [--figure docs/disturbances.png]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from handeye_core import presets
from handeye_core.batch import run_batch
from handeye_core.sim import Simulation
from handeye_core.sweep import with_values

LAWS = ("adrc", "ladrc", "ibvs", "broyden")


def _fmt(v: float | None, digits: int = 3) -> str:
    return "-" if v is None else f"{v:.{digits}g}"


def table() -> None:
    base = presets.load_builtin("disturbances")
    members = [with_values(base, {"controller.kind": k}) for k in LAWS]
    ms = run_batch(members).metrics
    events = base.disturbance
    print(f"{'event':28}" + "".join(f"{k:>24}" for k in LAWS))
    print(f"{'':28}" + "".join(f"{'peak / recovery / IAE':>24}" for _ in LAWS))
    for i, d in enumerate(events):
        label = f"{d.t0_s:g} s {d.kind}"
        cells = []
        for m in ms:
            e = m.events[i]
            cells.append(f"{_fmt(e.peak_px)} / {_fmt(e.recovery_s)} / {_fmt(e.iae_px_s)}")
        print(f"{label:28}" + "".join(f"{c:>24}" for c in cells))
    print(f"{'steady RMS x / y (px)':28}" + "".join(
        f"{_fmt(m.steady_rms_px[0])} / {_fmt(m.steady_rms_px[1]):<6}".rjust(24) for m in ms))


def timing(repeat: int) -> None:
    base = presets.load_builtin("disturbances")
    quiet = base.model_copy(update={"disturbance": []})
    for label, p in (("with its 6 events", base), ("without events", quiet)):
        Simulation(p, record=False).run()  # compiled and warm
        best = min(_timed(p) for _ in range(repeat))
        frames = round(p.scenario.duration_s / p.frame_dt_s)
        print(f"kernel, disturbances preset {label:18} {1e6 * best / frames:.3f} us/frame")


def _timed(p) -> float:
    t0 = time.perf_counter()
    Simulation(p, record=False).run()
    return time.perf_counter() - t0


def figure(out: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    base = presets.load_builtin("disturbances")
    fig, axes = plt.subplots(len(LAWS), 1, figsize=(9, 7.5), dpi=110, sharex=True)
    for ax, kind in zip(axes, LAWS):
        res = Simulation(with_values(base, {"controller.kind": kind})).run()
        t = res.trace["t"]
        e = np.hypot(res.trace["p_x"] - res.trace["p_ref_x"], res.trace["p_y"] - res.trace["p_ref_y"])
        ax.plot(t, e, lw=0.6, color="C0")
        for d in base.disturbance:
            ax.axvline(d.t0_s, color="C3", lw=0.6, ls="--")
        ax.axhline(base.metrics.band_px, color="0.5", lw=0.6, ls=":")
        ax.set_ylim(0, 40)
        ax.set_ylabel("|e| (px)")
        ax.set_title(f"{kind}: steady RMS {_fmt(res.metrics.steady_rms_px[0])} / "
                     f"{_fmt(res.metrics.steady_rms_px[1])} px", fontsize=9, loc="left")
    for d in base.disturbance:
        axes[0].annotate(d.kind.replace("_", " "), (d.t0_s, 40), fontsize=7, color="C3",
                         rotation=90, va="top", ha="right")
    axes[-1].set_xlabel("t (s)")
    axes[-1].set_xlim(10, 60)
    fig.suptitle("the disturbances preset: six events (dashed), band 5 px (dotted)", fontsize=10)
    fig.tight_layout()
    fig.savefig(out)
    print(f"wrote {out}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--figure", help="also draw |e| of the four laws (PNG)")
    a = ap.parse_args()
    print(f"load average {os.getloadavg()[0]:.2f}")
    table()
    timing(max(1, a.repeat))
    if a.figure:
        figure(a.figure)


if __name__ == "__main__":
    main()
