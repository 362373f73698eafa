"""The servo-delay study: gains tuned over camera poses on the kinematic arm, against gains
retuned on the dynamic arm (MuJoCo) with a late servo, across a servo delay grid.

Everything runs through the core's own APIs: ``robust.pose_grid`` and ``robust.robust_tune``
for the two tunes, ``study.run_study`` for the evaluation. The set-up (all stated in the
printout):

- base: ``paper-simulation`` on the UR5 (``robot.kinematics = "arm"``), a 20 ms camera,
  ``--duration`` s runs (steady window from metrics.settle_s = 10 s);
- poses: the robustness study's grid, yaw and pitch ``--grid`` (default ``-20:20:3``: 9 poses);
- tune K: the robust tune (worst pose, CMA-ES, the 13 tied ADRC gains) on the kinematic arm,
  ``--gens-kinematic`` generations;
- tune R: the same tune on the dynamic arm (MuJoCo, 2 ms step, ``--bandwidth`` Hz servos) with
  the largest delay of the grid, started from the paper's gains and K's, ``--gens-retune``
  generations;
- evaluation: the paper's gains, K and R on every pose, on the kinematic arm and on the dynamic
  arm at each servo delay of ``--delays`` (ms), seed 0 (the tunes used seed 1: unseen noise).

Then, as a wider look at the nominal pose, ``--presets`` (shipped presets) on the kinematic arm
and on the dynamic arm without and with the largest delay (one batch, ``run_batch``): their
steady RMS per axis.

A pose holds when its run catches the target (no divergence) and its steady RMS (worse axis)
is within ``--max-rms`` px (the paper preset's own ``expect.max_steady_rms_px``).

Prints the table (markdown) and writes the figure (``--figure``, default
docs/mujoco-delay-study.png; needs matplotlib) and, with ``--save-retuned PATH``, R as a preset.

Usage: python benchmarks/study_servo_delay.py [--gens-kinematic 30] [--gens-retune 20]
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from handeye_core.batch import run_batch
from handeye_core.params import Preset
from handeye_core.presets import load_builtin, save, to_dict
from handeye_core.robust import pose_grid, robust_tune
from handeye_core.study import PresetMap, StudyPreset, StudySpec, run_study

ROOT = Path(__file__).resolve().parent.parent
BASE_OVERRIDES = {"robot.kinematics": "arm", "camera.frame_period_s": 0.02,
                  "mujoco.timestep_s": 0.002}


def plant(preset: Preset, delay_ms: float | None, bandwidth_hz: float) -> Preset:
    """``preset``'s gains on the kinematic arm (delay None) or on the dynamic arm with that
    servo delay."""
    data = to_dict(preset)
    data.pop("meta", None)
    data.pop("expect", None)
    if delay_ms is None:
        data["robot"]["kinematics"] = "arm"
    else:
        data["robot"]["kinematics"] = "mujoco"
        data["mujoco"]["servo_delay_s"] = delay_ms / 1000.0
        data["mujoco"]["servo_bandwidth_hz"] = bandwidth_hz
    return Preset.model_validate(data)


def summary(m: PresetMap, max_rms: float) -> dict[str, Any]:
    """Caught poses, poses within max_rms, worst steady RMS of the caught poses."""
    s = m.summary()
    held = int((np.isfinite(m.rms) & (m.rms <= max_rms) & (m.state == "ok")).sum())
    return {"caught": s["caught"], "held": held, "poses": s["in_view"],
            "worst": s["worst_steady_rms_px"], "median": s["median_steady_rms_px"]}


def cell(s: dict[str, Any]) -> str:
    worst = "-" if s["worst"] is None else f"{s['worst']:.2f}"
    return f"{s['held']}/{s['poses']} ({worst})"


def figure(path: Path, delays: list[float], table: dict[str, dict[str, dict[str, Any]]],
           max_rms: float, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 3.8))
    xs = list(range(len(delays) + 1))
    labels = ["kinematic\narm"] + [f"MuJoCo\n{d:g} ms" for d in delays]
    # distinct styles, so that two gain sets with the same figures both show
    styles = {"paper gains": dict(marker="o", ls="-", ms=6),
              "tuned on the kinematic arm": dict(marker="s", ls="--", ms=11, mfc="none", mew=2),
              "retuned on the dynamic arm": dict(marker="^", ls="-", ms=6)}
    for name, row in table.items():
        cols = ["kinematic"] + [f"{d:g}" for d in delays]
        worst = [row[c]["worst"] if row[c]["caught"] == row[c]["poses"] else np.nan
                 for c in cols]
        held = [row[c]["held"] for c in cols]
        ax1.plot(xs, worst, label=name, **styles.get(name, {}))
        ax2.plot(xs, held, label=name, **styles.get(name, {}))
    ax1.axhline(max_rms, color="grey", ls=":", lw=1)
    ax1.set_yscale("log")
    ax1.yaxis.set_major_locator(matplotlib.ticker.FixedLocator([1, 2, 5, 10, 20, 50, 100]))
    ax1.yaxis.set_major_formatter(matplotlib.ticker.ScalarFormatter())
    ax1.yaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
    ax1.set_ylabel("worst pose's steady RMS, px\n(gap: a pose not caught)")
    poses = next(iter(next(iter(table.values())).values()))["poses"]
    ax2.set_ylim(-0.5, poses + 0.5)
    ax2.set_ylabel(f"poses held (of {poses}, RMS <= {max_rms:g} px)")
    for ax in (ax1, ax2):
        ax.set_xticks(xs, labels, fontsize=8)
        ax.grid(alpha=0.3)
    ax2.legend(fontsize=8, loc="lower left")
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


PRESETS = "paper-simulation,paper-simulation-tuned,ladrc-circle,square-arm,ibvs-circle"


def presets_table(names: list[str], delay_ms: float, bandwidth_hz: float,
                  duration_s: float) -> None:
    """Steady RMS (x / y, px) of shipped presets on the UR5 with a 20 ms camera: the kinematic
    arm, the dynamic arm with no delay and with ``delay_ms``."""
    cols = [None, 0.0, delay_ms]
    runs = []
    for name in names:
        base = load_builtin(name, {**BASE_OVERRIDES, "scenario.duration_s": duration_s,
                                   "metrics.settle_s": min(8.0, duration_s / 2)})
        runs += [plant(base, d, bandwidth_hz) for d in cols]
    t = time.perf_counter()
    result = run_batch(runs)
    print(f"\nshipped presets at the nominal pose, steady RMS x / y px ({duration_s:g} s, "
          f"steady from {min(8.0, duration_s / 2):g} s; {len(runs)} runs, "
          f"{time.perf_counter() - t:.0f} s):\n")
    print(f"| preset | kinematic arm | MuJoCo, 0 ms | MuJoCo, {delay_ms:g} ms |")
    print("|---|---|---|---|")
    for i, name in enumerate(names):
        cells = []
        for m in result.metrics[3 * i:3 * i + 3]:
            rx, ry = m.steady_rms_px
            cells.append(f"{m.status}" if rx is None else f"{rx:.2f} / {ry:.2f}")
        print(f"| {name} | " + " | ".join(cells) + " |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grid", default="-20:20:3", help="yaw and pitch A:B:N, deg")
    ap.add_argument("--duration", type=float, default=16.0, help="run length, s")
    ap.add_argument("--delays", default="0,10,20,40", help="servo delays, ms")
    ap.add_argument("--bandwidth", type=float, default=20.0, help="servo bandwidth, Hz")
    ap.add_argument("--gens-kinematic", type=int, default=30)
    ap.add_argument("--gens-retune", type=int, default=20)
    ap.add_argument("--max-rms", type=float, default=2.0, help="a pose holds within this, px")
    ap.add_argument("--figure", default=str(ROOT / "docs" / "mujoco-delay-study.png"))
    ap.add_argument("--save-retuned", default="", help="write tune R as a preset here")
    ap.add_argument("--presets", default=PRESETS, help="the nominal-pose table's presets ('' "
                    "for none)")
    args = ap.parse_args()
    delays = [float(d) for d in args.delays.split(",")]
    t_all = time.perf_counter()
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")

    kin = load_builtin("paper-simulation", BASE_OVERRIDES)
    dyn = plant(kin, max(delays), args.bandwidth)

    def grid(p: Preset):
        return pose_grid(p, args.grid, args.grid, seeds=1, duration_s=args.duration)

    print(f"poses: {grid(kin).describe()}; {args.duration:g} s runs, 20 ms camera")
    t = time.perf_counter()
    tuned_k = robust_tune(kin, grid(kin), max_generations=args.gens_kinematic, budget_s=1e9,
                          base_name="paper-simulation (kinematic arm)")
    print(f"tune K (kinematic arm): {tuned_k.generations} generations, {tuned_k.evaluations} "
          f"sets, worst cost {tuned_k.cost_before:.3g} -> {tuned_k.cost_after:.3g}, "
          f"{time.perf_counter() - t:.0f} s")
    t = time.perf_counter()
    tuned_r = robust_tune(dyn, grid(dyn), max_generations=args.gens_retune, budget_s=1e9,
                          starts=[tuned_k.values],
                          base_name=f"paper-simulation (MuJoCo arm, {max(delays):g} ms delay)")
    print(f"tune R (MuJoCo arm, {args.bandwidth:g} Hz servos, {max(delays):g} ms delay): "
          f"{tuned_r.generations} generations, {tuned_r.evaluations} sets, worst cost "
          f"{tuned_r.cost_before:.3g} -> {tuned_r.cost_after:.3g}, "
          f"{time.perf_counter() - t:.0f} s")
    if args.save_retuned:
        save(tuned_r.preset, args.save_retuned)
        print(f"wrote {args.save_retuned}")

    gains = {"paper gains": kin, "tuned on the kinematic arm": tuned_k.preset,
             "retuned on the dynamic arm": tuned_r.preset}
    columns: dict[str, float | None] = {"kinematic": None}
    columns.update({f"{d:g}": d for d in delays})
    presets = [StudyPreset(f"{g}|{c}", plant(p, d, args.bandwidth))
               for g, p in gains.items() for c, d in columns.items()]
    g = grid(kin).spec
    t = time.perf_counter()
    result, _ = run_study(StudySpec(presets, g.yaw, g.pitch, None, 1, args.duration))
    print(f"evaluation: {len(presets)} presets x {len(g.yaw) * len(g.pitch)} poses, seed 0, "
          f"{time.perf_counter() - t:.0f} s")
    table: dict[str, dict[str, dict[str, Any]]] = {}
    for m in result.maps():
        name, col = m.name.split("|")
        table.setdefault(name, {})[col] = summary(m, args.max_rms)

    print(f"\nposes held (steady RMS <= {args.max_rms:g} px; worst caught pose's RMS, px), "
          f"servo bandwidth {args.bandwidth:g} Hz:\n")
    print("| gains | kinematic arm | " + " | ".join(f"MuJoCo, {d:g} ms" for d in delays) + " |")
    print("|---|" + "---|" * (len(delays) + 1))
    for name, row in table.items():
        print(f"| {name} | " + " | ".join(cell(row[c]) for c in columns) + " |")
    for name, row in table.items():
        lost = [c for c in columns if row[c]["caught"] < row[c]["poses"]]
        if lost:
            print(f"{name}: not caught at some pose on: {', '.join(lost)}")
    title = (f"paper-simulation on the UR5, {len(g.yaw)}x{len(g.pitch)} camera poses "
             f"({args.grid} deg), 20 ms camera, {args.bandwidth:g} Hz servos")
    try:
        figure(Path(args.figure), delays, table, args.max_rms, title)
        print(f"\nwrote {args.figure}")
    except ImportError:
        print("\nno figure: matplotlib is not installed (pip install -e \".[report]\")")
    if args.presets:
        presets_table(args.presets.split(","), max(delays), args.bandwidth, args.duration)
    print(f"total {time.perf_counter() - t_all:.0f} s")


if __name__ == "__main__":
    main()
