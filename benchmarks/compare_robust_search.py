"""Compare robust-tune searches on the same task, seeds and budget of simulated runs.

    python benchmarks/compare_robust_search.py --optimiser de --evaluate active --runs 20000 \
        --out /tmp/de-active [--seeds 1] [--also-from experiment-gains-circle]

Tunes paper-simulation's 13 ADRC gains (tied over both axes) for the worst pose of the default
+-40 deg 5 x 5 grid (20 s runs, as `study robustness`), stopping after ``--runs`` simulated runs
(a budget that does not depend on the machine's load, unlike wall time). Writes OUT.toml (the
tuned preset, [expect] measured at the nominal pose) and OUT.json (the best full-grid cost against
runs spent); prints the final full-grid cost. docs/robust-tuning.md quotes the figures.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from handeye_core import expect as expectations
from handeye_core import presets
from handeye_core.robust import Aggregate, pose_grid, robust_tune
from handeye_core.sweep import expand_key
from handeye_core.tune import DEFAULT_GAINS, tuning_seeds


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--optimiser", default="de")
    ap.add_argument("--evaluate", default="active")
    ap.add_argument("--runs", type=int, default=20000)
    ap.add_argument("--seeds", type=int, default=1)
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--also-from", action="append", default=[])
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    source, base = presets.resolve("paper-simulation", None)
    grid = pose_grid(base, seeds=a.seeds, duration_s=a.duration)
    starts = []
    for name in a.also_from:
        _, other = presets.resolve(name, None)
        starts.append({k: float(presets.get_key(other, expand_key(k)[0])) for k in DEFAULT_GAINS})
    trace: list[tuple[int, float, float]] = []
    t0 = time.perf_counter()

    def progress(p) -> bool:  # noqa: ANN001
        if not trace or trace[-1][2] != p.best_cost:
            trace.append((p.evaluations, round(time.perf_counter() - t0, 1), p.best_cost))
            print(f"{trace[-1]}", file=sys.stderr, flush=True)
        return False

    r = robust_tune(base, grid, DEFAULT_GAINS, tuning_seeds(base, a.seeds), Aggregate("worst"),
                    budget_s=1e9, base_name=source, progress=progress, optimiser=a.optimiser,
                    mode=a.evaluate, starts=starts, run_budget=a.runs)
    measured = expectations.measure(r.preset)
    presets.save(expectations.with_expect(r.preset, measured.expect), f"{a.out}.toml",
                 measured.comment)
    record = {"optimiser": a.optimiser, "evaluate": a.evaluate, "run_budget": a.runs,
              "runs": r.preset.meta.tuned.robust.runs, "generations": r.generations,
              "elapsed_s": round(r.elapsed_s, 1), "cost_before": r.cost_before,
              "cost_after": r.cost_after, "summary": r.summary, "values": r.values,
              "history": r.history, "trace": trace}
    Path(f"{a.out}.json").write_text(json.dumps(record, indent=1) + "\n")
    print(f"{a.optimiser} {a.evaluate}: worst-pose cost {r.cost_before:.4g} -> {r.cost_after:.4g} "
          f"in {record['runs']} runs, {r.generations} generations, {r.elapsed_s:.0f} s; "
          f"grid summary {r.summary}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
