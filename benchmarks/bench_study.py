"""Scaling of one robustness study from 1 to 2 Dask workers, against in-process, and the per-task
overhead.

    python benchmarks/bench_study.py [--runs 2025] [--duration 5] [--preset paper-simulation]
        [--repeats 3]

Runs the same study (one preset over a square yaw x pitch grid of about --runs poses, one seed)
four ways, each --repeats times (the best is kept: on a shared machine the other load only ever
slows a run down):

- in this process on numba's default threads (one per core: what the CLI does without --workers),
  and on one numba thread (the speed of one core, the reference for the workers);
- on a LocalCluster of 2 worker processes and of 1, started exactly as ``--workers N`` starts them
  (app.runtime.cluster.open_executor: one thread and NUMBA_NUM_THREADS=1 per worker), with the
  same chunks for both (the size the 2-worker run chooses). The clusters are started before the
  clock starts (start-up is printed apart).

Prints, for each: wall time, runs/s; then the speed-up and efficiency from 1 to 2 workers, the
2-worker cluster against in-process, and two overhead figures:

- per-task overhead: the wall time of a round trip of an empty chunk through the cluster (submit,
  schedule, run nothing, return), as a share of the mean chunk's compute time;
- total overhead: 1 - (compute time summed over chunks) / (workers x wall time): everything that is
  not simulation, including the tail where one worker waits for the last chunk.

Every cluster run's CSV is checked to equal the in-process one. The machine's load average is
printed before and after: on a shared machine the figures are pessimistic.
"""

from __future__ import annotations

import argparse
import math
import os
import time

import numba

from handeye_core.execution import Chunk, run_chunk
from handeye_core.presets import load_builtin
from handeye_core.study import StudyPreset, StudySpec, run_study


def _load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def _round_trip_s(ex, n: int = 200) -> float:
    """Mean wall seconds per empty chunk, n of them through the cluster one after another."""
    empty = Chunk({}, ())
    ex.result(ex.submit(run_chunk, empty))  # warm
    t0 = time.perf_counter()
    for _ in range(n):
        ex.result(ex.submit(run_chunk, empty))
    return (time.perf_counter() - t0) / n


def _best(repeats: int, once):
    """The fastest of ``repeats`` calls of ``once()`` (which returns (wall_s, ...))."""
    return min((once() for _ in range(repeats)), key=lambda r: r[0])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=2025, help="about this many runs (a square grid)")
    ap.add_argument("--duration", type=float, default=5.0, help="simulated s per run")
    ap.add_argument("--preset", default="paper-simulation")
    ap.add_argument("--repeats", type=int, default=3, help="runs of each case; the best is kept")
    args = ap.parse_args()

    from app.runtime.cluster import open_executor

    side = max(1, round(math.sqrt(args.runs)))
    step = 80.0 / max(1, side - 1)
    values = tuple(-40.0 + i * step for i in range(side))
    preset = load_builtin(args.preset, overrides={"metrics.settle_s": min(2.0, args.duration / 2)})
    spec = StudySpec([StudyPreset(args.preset, preset)], values, values, None, 1, args.duration)
    threads = numba.get_num_threads()
    print(f"study: {args.preset}, {side} x {side} poses = {spec.runs} runs of {args.duration:g} s "
          f"({spec.runs * args.duration / preset.sim.dt_s:.3g} run-steps), best of "
          f"{args.repeats}; load average {_load()} on {os.cpu_count()} CPUs")
    warm = StudySpec(spec.presets, values[:4], values[:4], None, 1, 0.2)
    run_study(warm)  # compile (or load) the kernel before any clock starts

    def in_process(n_threads: int):
        numba.set_num_threads(n_threads)
        try:
            t0 = time.perf_counter()
            res, runs = run_study(spec)
            return time.perf_counter() - t0, res, runs
        finally:
            numba.set_num_threads(threads)

    t_local, local, runs = _best(args.repeats, lambda: in_process(threads))
    print(f"in-process, {threads} numba threads: {t_local:7.2f} s  {spec.runs / t_local:7.1f} "
          f"runs/s  ({runs.chunks} batch call(s) of {runs.mean_chunk:.0f})")
    reference = local.csv_text()
    t_one, one, _ = _best(args.repeats, lambda: in_process(1))
    assert one.csv_text() == reference, "one thread differs from the default threads"
    print(f"in-process, 1 numba thread:  {t_one:7.2f} s  {spec.runs / t_one:7.1f} runs/s  "
          f"(speed-up of the threads: {t_one / t_local:.2f}x)")

    results = {}
    chunk = None
    for workers in (2, 1):
        t_start = time.perf_counter()
        with open_executor(workers=workers) as ex:
            started = time.perf_counter() - t_start
            ex.client.run(lambda: __import__("handeye_core.study"))  # imports warm everywhere
            run_study(warm, ex, chunk=1)  # and the kernel loaded from the cache on every worker

            def once(ex=ex):
                t0 = time.perf_counter()
                res, runs = run_study(spec, ex, chunk=chunk)
                return time.perf_counter() - t0, res, runs

            wall, res, runs = _best(args.repeats, once)
            chunk = chunk or max(runs.sizes)  # the 1-worker run reuses the 2's chunks
            rt = _round_trip_s(ex)
        assert res.csv_text() == reference, "a cluster run differs from the in-process one"
        per_chunk = runs.compute_s / max(1, runs.chunks)
        results[workers] = (wall, runs.compute_s, runs.chunks, per_chunk, rt)
        print(f"{workers} worker(s): {wall:7.2f} s  {spec.runs / wall:7.1f} runs/s  "
              f"({runs.chunks} chunks of {runs.mean_chunk:.0f} runs, {per_chunk:.2f} s each, "
              f"of which the workers got {runs.cpu_s / max(runs.compute_s, 1e-9) * 100:.0f} % "
              f"CPU; cluster start-up {started:.1f} s, not counted)")
    w1, w2 = results[1][0], results[2][0]
    speedup = w1 / w2
    print(f"speed-up 1 -> 2 workers: {speedup:.2f}x, efficiency {speedup / 2 * 100:.0f} %")
    print(f"2 workers against in-process on {threads} threads: {t_local / w2:.2f}x "
          f"({w2:.2f} s against {t_local:.2f} s); 1 worker against 1 in-process thread: "
          f"{t_one / w1:.2f}x")
    for workers, (wall, compute, chunks, per_chunk, rt) in sorted(results.items()):
        total = 1 - compute / (workers * wall)
        print(f"{workers} worker(s): per-task overhead {rt * 1e3:.1f} ms round trip = "
              f"{rt / per_chunk * 100:.2f} % of a chunk's {per_chunk:.2f} s; total overhead "
              f"{total * 100:.1f} % of {workers} x wall")
    print("CSV of every cluster run == in-process CSV: yes")
    print(f"load average after: {_load()}")


if __name__ == "__main__":
    main()
