"""The compiled kernel against the C reference loop of the paper circle, timed in the same run.

A step is one step of sim.dt_s of the hand (a camera frame of square-arm holds 20 of them).
Prints, for each case of docs/speed.md's table, the time per step (single run) or per run-step
(batches) and its ratio to the C loop of benchmarks/ref_circle.c (compiled here with cc -O2 when
a compiler is present): a headless single run of paper-simulation; a batch of 1024 ADRC point
runs; batches of 256 runs of square-arm, ibvs-circle, broyden-circle and ladrc-circle; and the
wall time of `handeye-dashboard run paper-simulation` cold (empty kernel cache, compilation
included) and warm, with their CPU seconds (less sensitive to other processes than the wall
time). Each figure is the best of --repeat runs. The machine's load average is
printed first: figures measured under load are pessimistic.

Usage: python benchmarks/bench_kernel.py [--repeat 3] [--duration 10] [--skip-cli]
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from handeye_core.batch import run_batch
from handeye_core.laws import facts
from handeye_core.presets import load_builtin
from handeye_core.sim import Simulation
from handeye_core.sweep import with_values

HERE = Path(__file__).resolve().parent


def c_reference_us(steps: int = 60000, repeat: int = 5) -> float | None:
    """Best µs per step of the C loop, or None without a C compiler."""
    cc = shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
    if cc is None:
        return None
    with tempfile.TemporaryDirectory() as tmp:
        exe = Path(tmp) / "ref_circle"
        subprocess.run([cc, "-O2", "-o", str(exe), str(HERE / "ref_circle.c"), "-lm"], check=True)
        out = subprocess.run([str(exe), str(steps), str(repeat)], check=True, capture_output=True,
                             text=True).stdout
    return float(out.split()[0])


def best(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)


def single_us(repeat: int) -> float:
    p = load_builtin("paper-simulation")
    steps = round(p.scenario.duration_s / p.frame_dt_s)
    Simulation(p, record=False).run()  # compile / load the cache
    return best(lambda: Simulation(p, record=False).run(), repeat) / steps * 1e6


def chunk_us(name: str, n: int, repeat: int) -> float:
    """Best µs per run-step over kernel calls of one noise block (4096 frames): the kernel's own
    cost with the least interference from other processes (the C figure is a best too)."""
    from handeye_core.members import Members

    p = load_builtin(name, overrides={"scenario.duration_s": 120.0})
    members = Members([with_values(p, {"noise.seed": i}) for i in range(n)])
    members.advance(1)
    best_s = float("inf")
    for _ in range(repeat * 4):
        start = time.perf_counter()
        frames, _ = members.advance(4096)
        if frames < 64:
            break
        best_s = min(best_s, (time.perf_counter() - start) / (frames * n * p.steps_per_frame))
    return best_s * 1e6


def batch_us(name: str, n: int, duration_s: float, repeat: int) -> float:
    base = load_builtin(name, overrides={"scenario.duration_s": duration_s})
    members = [with_values(base, {"noise.seed": i}) for i in range(n)]
    if facts(base.controller.kind).axis_gains:  # different gains too, as in a sweep
        ks = np.geomspace(0.7, 1.4, n) * base.controller.x.k0
        members = [with_values(m, {"controller.*.k0": float(k)}) for m, k in zip(members, ks)]
    run_steps = n * round(duration_s / base.sim.dt_s)  # hand steps of dt (several per frame)
    run_batch(members[:2])
    return best(lambda: run_batch(members), repeat) / run_steps * 1e6


def cli_s(cache: str | None) -> tuple[float, float]:
    """Wall and CPU (user + system) seconds of `run paper-simulation` in a new process."""
    env = dict(os.environ)
    if cache is not None:
        env["NUMBA_CACHE_DIR"] = cache
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    subprocess.run([sys.executable, "-m", "app.cli", "run", "paper-simulation"], check=True,
                   capture_output=True, env=env, cwd=HERE.parent)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--duration", type=float, default=10.0, help="simulated s of batch runs")
    parser.add_argument("--skip-cli", action="store_true")
    args = parser.parse_args()
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores; "
          f"numba threads {os.environ.get('NUMBA_NUM_THREADS', 'default')}")
    c = c_reference_us()
    print(f"C reference (paper circle)         {c:8.3f} us/step" if c else "C reference: no cc")

    def line(label: str, us: float, target: str) -> None:
        ratio = f"{us / c:6.2f}x C" if c else ""
        print(f"{label:34s} {us:8.3f} us   {ratio}   (target {target})")

    line("single run, paper circle", single_us(args.repeat), "<= 3x C per step")
    line("  its kernel calls (best chunk)", chunk_us("paper-simulation", 1, args.repeat), "")
    line("  1024 members (best chunk)", chunk_us("paper-simulation", 1024, args.repeat), "")
    line("batch 1024 ADRC point runs", batch_us("paper-simulation", 1024, args.duration,
                                                args.repeat), "<= 1x C per run-step")
    for name in ("square-arm", "ibvs-circle", "broyden-circle", "ladrc-circle"):
        line(f"batch 256 {name}", batch_us(name, 256, args.duration, args.repeat),
             "<= 3x C per run-step")
    if not args.skip_cli:
        with tempfile.TemporaryDirectory() as cache:
            cold, cold_cpu = cli_s(cache)
            warm, warm_cpu = min(cli_s(cache) for _ in range(args.repeat))
        print(f"{'run paper-simulation, cold':34s} {cold:8.2f} s    ({cold_cpu:.2f} s of CPU; "
              "target <= 15 s, compilation included)")
        print(f"{'run paper-simulation, warm':34s} {warm:8.2f} s    ({warm_cpu:.2f} s of CPU; "
              "target <= 1.5 s)")


if __name__ == "__main__":
    main()
