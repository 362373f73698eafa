"""The loop under a speed limit: steady error with the anti-windup and without it.

For each preset and each hand-speed limit (robot.speed_limit_mm_s; 0 = none) it runs the preset
twice, with controller.feed_applied = true (the observer is fed the applied command, the default)
and false (fed its own command, the paper's loop), and prints per run: the steady RMS error per
axis (px), the control effort RMS (mm/s), the peak applied speed and the peak speed the law
commanded (mm/s), and the share of frames whose command the limit cut.

Then the rig's first try (--rig, on by default): `handeye-dashboard rig` on paper-simulation with
nothing set (its defaults: 40 ms frames, 40 substeps, the 100 mm/s clip, the sim camera and arm),
stepped on a simulated clock, 40 s armed, with the anti-windup and without: the steady RMS of the
rig's own rows (t >= 10 s after Arm) and the frames whose command the clip cut.

With --figure FILE (needs the report extra, matplotlib) it also draws the image-y error of
paper-simulation at 100 mm/s, both ways, and writes it as PNG (docs/limits.png is made so).

Usage: python benchmarks/bench_limits.py [--preset NAME ...] [--limits 0,300,150,100]
       [--no-rig] [--figure docs/limits.png]
"""

from __future__ import annotations

import argparse
import os

import numpy as np

from handeye_core import presets
from handeye_core.batch import run_batch
from handeye_core.sim import Simulation
from handeye_core.sweep import with_values


def _fmt(pair) -> str:
    return " / ".join("-" if v is None else f"{v:.2f}" for v in pair)


def table(names: list[str], limits: list[float]) -> None:
    print(f"load average {os.getloadavg()[0]:.2f}")
    print(f"{'preset':18} {'limit':>6} {'anti-windup':>11} {'steady RMS x / y px':>20} "
          f"{'effort RMS x / y':>17} {'peak applied':>12} {'peak law':>9} {'clipped':>8}")
    for name in names:
        base = presets.load_builtin(name)
        runs = [(v, feed) for v in limits for feed in (False, True)]
        members = [with_values(base, {"robot.speed_limit_mm_s": v,
                                      "controller.feed_applied": feed}) for v, feed in runs]
        for (v, feed), p, m in zip(runs, members, run_batch(members).metrics):
            peak = max(abs(x) for x in m.effort_max_mm_s if x is not None)
            clipped = 100.0 * m.clipped_frames / max(m.steps, 1)
            print(f"{name:18} {('none' if v == 0 else f'{v:g}'):>6} {('on' if feed else 'off'):>11} "
                  f"{_fmt(m.steady_rms_px):>20} {_fmt(m.effort_rms_mm_s):>17} {peak:>12.0f} "
                  f"{m.command_peak_mm_s:>9.0f} {clipped:>7.1f}%")


def rig_first_try() -> None:
    from app.rig.config import rig_preset
    from app.rig.cameras import SimCamera
    from app.rig.robots import SimRobot
    from app.rig.loop import RIG_INDEX as I
    from app.rig.loop import RigLoop

    print("rig, first try (paper-simulation, the rig's defaults, 40 s armed):")
    for feed in (False, True):
        base = presets.load_builtin("paper-simulation", {"controller.feed_applied": feed})
        p, _ = rig_preset(base, base, set(), "sim")
        robot = SimRobot(p)
        loop = RigLoop(p, SimCamera(p, robot), robot)
        frames = int(round(1.0 / p.frame_dt_s))
        for k in range(frames):
            loop.step(k * p.frame_dt_s)
        why = loop.arm()
        if why:
            print(f"  Arm refused: {why}")
            return
        armed_at = frames * p.frame_dt_s
        for k in range(frames, frames + int(round(40.0 / p.frame_dt_s))):
            loop.step(k * p.frame_dt_s)
        rows = loop.snapshot()
        steady = rows[:, 0] >= armed_at + 10.0
        rms = [float(np.sqrt(np.mean((rows[steady, I[f"p_{a}"]] - rows[steady, I[f"p_ref_{a}"]])
                                     ** 2))) for a in "xy"]
        cut = np.hypot(rows[:, I["u_law_x"]], rows[:, I["u_law_y"]]) > p.rig.speed_limit_mm_s
        print(f"  anti-windup {'on ' if feed else 'off'}: steady RMS x / y {rms[0]:.2f} / "
              f"{rms[1]:.2f} px, clipped {100.0 * cut.mean():.1f}% of frames, "
              f"stops: {[s.reason for s in loop.stops.all()] or 'none'}")


def figure(out: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    base = presets.load_builtin("paper-simulation")
    fig, ax = plt.subplots(figsize=(8, 3.2), dpi=120)
    for feed, label, style in ((False, "fed its own command (paper's loop)", "C3"),
                               (True, "fed the applied command (anti-windup)", "C0")):
        p = with_values(base, {"robot.speed_limit_mm_s": 100.0, "controller.feed_applied": feed})
        res = Simulation(p).run()
        t, e = res.trace["t"], res.trace["p_y"] - res.trace["p_ref_y"]
        rms = res.metrics.steady_rms_px[1]
        ax.plot(t, e, style, lw=0.7, label=f"{label}: steady RMS {rms:.2f} px")
    ax.axvspan(base.metrics.settle_s, float(t[-1]), color="0.93", zorder=0)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("image-y error e_y (px)")
    ax.set_ylim(-40, 40)
    ax.set_title("paper-simulation, hand speed limited to 100 mm/s")
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(out)
    print(f"wrote {out}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", action="append", help="built-in preset (repeatable)")
    ap.add_argument("--limits", default="0,300,150,100", help="speed limits, mm/s (0 = none)")
    ap.add_argument("--figure", help="also write the comparison figure (PNG)")
    ap.add_argument("--no-rig", action="store_true", help="skip the rig's first try")
    a = ap.parse_args()
    limits = [float(v) for v in a.limits.split(",")]
    if not all(np.isfinite(limits)) or min(limits) < 0:
        ap.error("--limits: comma-separated speeds >= 0 mm/s")
    table(a.preset or ["paper-simulation", "square-arm"], limits)
    if not a.no_rig:
        rig_first_try()
    if a.figure:
        figure(a.figure)


if __name__ == "__main__":
    main()
