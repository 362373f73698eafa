"""Cost of one closed-loop step of a headless run (the paper circle at dt = 1 ms, one core).

Prints microseconds per step for: the step alone (no trace kept), the step with its trace row
kept, and a whole `run` including building the trace and computing the metrics.
Usage: python benchmarks/bench_step.py [--repeat N]
"""

from __future__ import annotations

import argparse
import time

from handeye_core.presets import load_builtin
from handeye_core.sim import Simulation


def per_step_us(preset, record: bool, whole_run: bool) -> float:
    sim = Simulation(preset, record=record)
    start = time.perf_counter()
    if whole_run:
        sim.run()
    else:
        while sim.step() is not None:
            pass
    return (time.perf_counter() - start) / sim.frame * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5, help="runs per figure; the best is shown")
    parser.add_argument("--preset", default="paper-simulation")
    args = parser.parse_args()
    preset = load_builtin(args.preset)
    steps = round(preset.scenario.duration_s / preset.frame_dt_s)
    print(f"preset {args.preset}: {steps} steps of {preset.sim.dt_s * 1e3:g} ms, best of {args.repeat}")
    for label, record, whole in (("step, no trace", False, False), ("step + trace row", True, False),
                                 ("whole run (trace + metrics)", True, True)):
        best = min(per_step_us(preset, record, whole) for _ in range(args.repeat))
        print(f"  {label:30s} {best:6.2f} us/step")


if __name__ == "__main__":
    main()
