"""Scaling of one robustness study from 1 to 2 Dask workers, and the per-task overhead.

    python benchmarks/bench_study.py [--runs 2025] [--duration 5] [--preset paper-simulation]

Runs the same study (one preset over a square yaw x pitch grid of about --runs poses, one seed)
three ways: in this process, on a LocalCluster of 1 worker process and of 2, with the same chunks
for both clusters (the size the 2-worker run chooses). The clusters are started before the clock
starts (start-up is printed apart). Prints, for each: wall time, runs/s; then the speed-up and
efficiency from 1 to 2 workers, and two overhead figures:

- per-task overhead: the wall time of a round trip of an empty chunk through the cluster (submit,
  schedule, run nothing, return), as a share of the mean chunk's compute time;
- total overhead: 1 - (compute time summed over chunks) / (workers x wall time): everything that is
  not simulation, including the tail where one worker waits for the last chunk.

Every cluster run's CSV is checked to equal the in-process one. The machine's load average is
printed before and after: on a shared machine the figures are pessimistic.
"""

from __future__ import annotations

import argparse
import logging
import math
import os
import time

from handeye_core.execution import Chunk, run_chunk
from handeye_core.presets import load_builtin
from handeye_core.study import StudyPreset, StudySpec, run_study


def _load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def _round_trip_s(client, n: int = 200) -> float:
    """Mean wall seconds per empty chunk, n of them through the cluster one after another."""
    empty = Chunk({}, ())
    client.submit(run_chunk, empty, pure=False).result()  # warm
    t0 = time.perf_counter()
    for _ in range(n):
        client.submit(run_chunk, empty, pure=False).result()
    return (time.perf_counter() - t0) / n


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=2025, help="about this many runs (a square grid)")
    ap.add_argument("--duration", type=float, default=5.0, help="simulated s per run")
    ap.add_argument("--preset", default="paper-simulation")
    args = ap.parse_args()
    import distributed

    from app.runtime.cluster import DaskExecutor

    side = max(1, round(math.sqrt(args.runs)))
    step = 80.0 / max(1, side - 1)
    values = tuple(-40.0 + i * step for i in range(side))
    preset = load_builtin(args.preset, overrides={"metrics.settle_s": min(2.0, args.duration / 2)})
    spec = StudySpec([StudyPreset(args.preset, preset)], values, values, None, 1, args.duration)
    print(f"study: {args.preset}, {side} x {side} poses = {spec.runs} runs of {args.duration:g} s "
          f"({spec.runs * args.duration / preset.sim.dt_s:.3g} run-steps); load average "
          f"{_load()} on {os.cpu_count()} CPUs")

    t0 = time.perf_counter()
    local, runs = run_study(spec)
    t_local = time.perf_counter() - t0
    print(f"in-process : {t_local:7.2f} s  {spec.runs / t_local:7.1f} runs/s  "
          f"({runs.chunks} batch call(s) of {runs.mean_chunk:.0f})")
    reference = local.csv_text()

    results = {}
    chunk = None
    for workers in (2, 1):
        t_start = time.perf_counter()
        cluster = distributed.LocalCluster(n_workers=workers, threads_per_worker=1,
                                           processes=True, dashboard_address=None,
                                           silence_logs=logging.ERROR)
        client = distributed.Client(cluster)
        client.wait_for_workers(workers)
        started = time.perf_counter() - t_start
        try:
            ex = DaskExecutor(client, f"{workers} workers")
            client.run(lambda: __import__("handeye_core.study"))  # imports warm on every worker
            t0 = time.perf_counter()
            res, runs = run_study(spec, ex, chunk=chunk)
            wall = time.perf_counter() - t0
            chunk = chunk or round(runs.mean_chunk)  # the 1-worker run reuses the 2's chunks
            rt = _round_trip_s(client)
        finally:
            client.close()
            cluster.close()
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
    for workers, (wall, compute, chunks, per_chunk, rt) in sorted(results.items()):
        total = 1 - compute / (workers * wall)
        print(f"{workers} worker(s): per-task overhead {rt * 1e3:.1f} ms round trip = "
              f"{rt / per_chunk * 100:.2f} % of a chunk's {per_chunk:.2f} s; total overhead "
              f"{total * 100:.1f} % of {workers} x wall")
    print("CSV of every cluster run == in-process CSV: yes")
    print(f"load average after: {_load()}")


if __name__ == "__main__":
    main()
