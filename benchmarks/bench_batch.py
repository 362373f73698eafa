"""The batch engine (run_batch on the compiled kernel): run-step cost, the sweep and tuning targets.

Prints, after the load average and numba's thread count (figures measured under load are
pessimistic):
- the kernel's first call in this process (loading numba's cache, or compiling);
- the cost per run-step of a batch of N paper-circle ADRC runs (dt = 1 ms, 3 s each, k0 spread
  over 30-120) for N = 1, 16, 128, 1024, best of --repeat, and its ratio to the C reference loop
  of the same model (benchmarks/ref_circle.c, timed in the same run when a C compiler is present);
- a 32 x 32 sweep of the paper circle (1024 runs of 60 s at dt = 1 ms): wall time, cost per
  run-step, peak traced memory (tracemalloc, on a 5 s version of the same sweep) and max RSS;
- a tune of paper-simulation with the default 60 s budget: evaluations and generations reached,
  and its steady RMS, catch-up and chatter on noise seeds 100-109 it never saw, against the
  shipped preset.

Usage: python benchmarks/bench_batch.py [--repeat 3] [--skip-sweep] [--skip-tune] [--budget-s 60]
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import time
import tracemalloc
from pathlib import Path

import numba
import numpy as np

from handeye_core.batch import run_batch
from handeye_core.presets import load_builtin
from handeye_core.sweep import parse_grid, sweep, with_values
from handeye_core.tune import tune

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_kernel import c_reference_us  # noqa: E402  (the C loop, compiled and timed once)


def paper_batch(n: int, duration_s: float) -> list:
    """n paper-circle presets, k0 spread geometrically over 30-120."""
    base = load_builtin("paper-simulation", overrides={"scenario.duration_s": duration_s})
    return [with_values(base, {"controller.*.k0": float(k)}) for k in np.geomspace(30.0, 120.0, n)]


def per_run_step_us(n: int, duration_s: float, repeat: int) -> float:
    """Best µs per run-step of run_batch over n members."""
    batch = paper_batch(n, duration_s)
    steps = n * duration_s / batch[0].sim.dt_s
    best = float("inf")
    for _ in range(repeat):
        start = time.perf_counter()
        run_batch(batch)
        best = min(best, time.perf_counter() - start)
    return best / steps * 1e6


def mean_over(presets, seeds, fn) -> float:
    runs = [with_values(p, {"noise.seed": s}) for p in presets for s in seeds]
    return float(np.mean([fn(m) for m in run_batch(runs).metrics]))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--skip-sweep", action="store_true")
    parser.add_argument("--skip-tune", action="store_true")
    parser.add_argument("--budget-s", type=float, default=60.0)
    args = parser.parse_args()

    load = os.getloadavg()
    print(f"load average {load[0]:.2f} / {load[1]:.2f} / {load[2]:.2f} (1 / 5 / 15 min) on "
          f"{os.cpu_count()} cores; numba threads {numba.get_num_threads()}")
    start = time.perf_counter()
    run_batch(paper_batch(1, 0.01))
    print(f"kernel's first call in this process (cache load or compile): "
          f"{time.perf_counter() - start:.2f} s")
    c_us = c_reference_us()
    print("C reference loop of the paper circle: "
          + (f"{c_us:.3f} us per step" if c_us else "not timed (no C compiler)"))

    print(f"run_batch, paper circle ADRC, dt = 1 ms, 3 s runs, best of {args.repeat}:")
    for n in (1, 16, 128, 1024):
        us = per_run_step_us(n, 3.0, args.repeat)
        ratio = f" = {us / c_us:.2f}x C" if c_us else ""
        print(f"  N = {n:5d}: {us:.3f} us per run-step{ratio}")

    if not args.skip_sweep:
        base = load_builtin("paper-simulation")
        axes = [parse_grid("controller.*.k0=log:20:200:32"),
                parse_grid("controller.*.r=log:5:200:32")]
        start = time.perf_counter()
        result = sweep(base, axes)
        elapsed = time.perf_counter() - start
        rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        # The members' state does not grow with the run length (no per-step traces), so the
        # traced peak of a 5 s version of the same sweep is the 60 s one's.
        tracemalloc.start()
        sweep(with_values(base, {"scenario.duration_s": 5.0}), axes)
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        steps = 1024 * base.scenario.duration_s / base.sim.dt_s
        us = elapsed / steps * 1e6
        ratio = f" = {us / c_us:.2f}x C" if c_us else ""
        print(f"32 x 32 sweep of the paper circle (1024 runs x 60 s): {elapsed:.1f} s "
              f"({us:.3f} us per run-step{ratio}; target 30 s), peak traced memory "
              f"{peak / 2**20:.0f} MB, max RSS {rss:.0f} MB (limit 500 MB); "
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
        print(f"load average at the end {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
