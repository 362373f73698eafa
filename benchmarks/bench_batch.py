"""Cost of the batch engine, the 32 x 32 sweep target and the 60 s tuning target (issue #4).

Prints: per-run-step cost of the vectorised ADRC batch at a few batch sizes; the time and peak
memory (tracemalloc: numpy allocations; and the process's max RSS) of a 32 x 32 sweep of the paper
circle (1024 runs of 60 s at dt = 1 ms); and a 60 s tune of paper-simulation, checked on noise
seeds it was not tuned on against the shipped preset.
Usage: python benchmarks/bench_batch.py [--skip-sweep] [--skip-tune] [--budget-s 60]
"""

from __future__ import annotations

import argparse
import resource
import time
import tracemalloc

import numpy as np

from handeye_core.batch import run_batch
from handeye_core.presets import load_builtin
from handeye_core.sweep import parse_grid, sweep, with_values
from handeye_core.tune import tune


def per_run_step(n: int, duration_s: float) -> float:
    base = load_builtin("paper-simulation", overrides={"scenario.duration_s": duration_s})
    ks = np.geomspace(30.0, 120.0, n)
    batch = [with_values(base, {"controller.*.k0": float(k)}) for k in ks]
    start = time.perf_counter()
    run_batch(batch)
    return (time.perf_counter() - start) / (n * duration_s / base.sim.dt_s) * 1e6


def mean_over(presets, seeds, fn) -> float:
    runs = [with_values(p, {"noise.seed": s}) for p in presets for s in seeds]
    return float(np.mean([fn(m) for m in run_batch(runs).metrics]))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--skip-sweep", action="store_true")
    parser.add_argument("--skip-tune", action="store_true")
    parser.add_argument("--budget-s", type=float, default=60.0)
    args = parser.parse_args()

    print("vectorised ADRC batch, paper circle, dt = 1 ms, one core:")
    for n in (16, 128, 1024):
        print(f"  N = {n:5d}: {per_run_step(n, 3.0):.3f} us per run-step")

    if not args.skip_sweep:
        base = load_builtin("paper-simulation")
        axes = [parse_grid("controller.*.k0=log:20:200:32"), parse_grid("controller.*.r=log:5:200:32")]
        start = time.perf_counter()
        result = sweep(base, axes)
        elapsed = time.perf_counter() - start
        rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        # tracemalloc slows numpy's many small allocations several-fold, so the traced peak is
        # taken on a 5 s version of the same sweep (no per-step traces: memory does not grow
        # with the duration).
        tracemalloc.start()
        sweep(with_values(base, {"scenario.duration_s": 5.0}), axes)
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        steps = 1024 * base.scenario.duration_s / base.sim.dt_s
        print(f"32 x 32 sweep of the paper circle (1024 runs x 60 s): {elapsed:.1f} s "
              f"({elapsed / steps * 1e6:.3f} us per run-step; target 30 s), "
              f"peak traced memory {peak / 2**20:.0f} MB, max RSS {rss:.0f} MB (limit 500 MB); "
              f"{sum(m.diverged for m in result.metrics)} diverged")

    if not args.skip_tune:
        base = load_builtin("paper-simulation")
        result = tune(base, budget_s=args.budget_s, base_name="paper-simulation")
        unseen = list(range(100, 110))

        def rms(m) -> float:
            return float(np.mean(m.steady_rms_px))

        def catch(m) -> float:
            return m.catch_up_s

        def chatter(m) -> float:
            return float(np.mean(m.chatter_mm_s2))

        b_rms, t_rms = mean_over([base], unseen, rms), mean_over([result.preset], unseen, rms)
        b_c, t_c = mean_over([base], unseen, catch), mean_over([result.preset], unseen, catch)
        b_ch, t_ch = mean_over([base], unseen, chatter), mean_over([result.preset], unseen, chatter)
        print(f"tune paper-simulation, budget {args.budget_s:g} s: {result.elapsed_s:.1f} s, "
              f"{result.evaluations} parameter sets, {result.generations} generations, "
              f"cost {result.cost_before:.3f} -> {result.cost_after:.3f} (seeds 1-3, 30 s runs)")
        print(f"  on unseen seeds 100-109, 60 s: steady RMS {b_rms:.3f} -> {t_rms:.3f} px "
              f"(ratio {t_rms / b_rms:.2f}, target <= 0.7); catch-up {b_c:.2f} -> {t_c:.2f} s; "
              f"chatter {b_ch:.0f} -> {t_ch:.0f} mm/s^2")


if __name__ == "__main__":
    main()
