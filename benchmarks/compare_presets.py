"""The shipped presets side by side on the paper circle: a Markdown table for docs/baselines.md.

Every built-in preset whose scenario is the paper's circle is run on the same noise seeds
(0 .. K-1, default 5), through the batch engine (the baselines fall back to single runs); the
table shows the mean over the seeds (worse axis for per-axis metrics) and whether the preset meets
its own [expect] on every seed. ``--variant`` adds rows for variants, e.g.
``--variant ibvs-circle:controller.ibvs.feedforward=false``; ``--preset FILE`` adds a preset file
(e.g. the output of ``handeye-dashboard tune``).
Usage: python benchmarks/compare_presets.py [--seeds K] [--variant NAME:KEY=VALUE[,KEY=VALUE]]
       [--preset FILE.toml ...]
"""

from __future__ import annotations

import argparse

import numpy as np

from handeye_core.batch import run_batch
from handeye_core.metrics import check_expect
from handeye_core.presets import builtin_names, load_builtin, parse_set_args, resolve
from handeye_core.sweep import with_values

DEFAULT_VARIANTS = (
    "ibvs-circle:controller.ibvs.feedforward=false",
    "broyden-circle:controller.broyden.feedforward=false",
    "ladrc-circle:controller.ladrc.feedforward=true",
)


def _worst(pair) -> float:
    return float("nan") if None in pair else max(pair)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--variant", action="append", default=None,
                        help="NAME:KEY=VALUE[,KEY=VALUE] (default: the feed-forward variants)")
    parser.add_argument("--preset", action="append", default=[], help="an extra preset file")
    args = parser.parse_args()
    rows: list[tuple[str, object, dict]] = []
    paper = load_builtin("paper-simulation").scenario
    for name in builtin_names():
        p = load_builtin(name)
        if p.scenario == paper and p.robot.kinematics == "point":
            rows.append((name, p, {}))
    for path in args.preset:
        source, p = resolve(path)
        rows.append((source, p, {}))
    for spec in args.variant if args.variant is not None else DEFAULT_VARIANTS:
        name, _, sets = spec.partition(":")
        over = parse_set_args(sets.split(","))
        rows.append((f"{name} ({sets})", with_values(load_builtin(name), over), over))
    seeds = list(range(args.seeds))
    runs = [with_values(p, {"noise.seed": s}) for _, p, _ in rows for s in seeds]
    metrics = run_batch(runs).metrics
    print(f"Paper circle (section 4.1 camera, noise 5/3 px clipped at 5 px, dt = 1 ms, 60 s); "
          f"mean over noise seeds {seeds[0]}-{seeds[-1]}; per-axis metrics: the worse axis.\n")
    print("| preset | kind | catch-up s | steady RMS px | steady max px | effort RMS mm/s "
          "| chatter mm/s² | own [expect] |")
    print("|---|---|---:|---:|---:|---:|---:|---|")
    for r, (label, p, over) in enumerate(rows):
        ms = metrics[r * len(seeds):(r + 1) * len(seeds)]
        if any(m.diverged for m in ms):
            print(f"| {label} | {p.controller.kind} | diverged | | | | | |")
            continue

        def mean(fn) -> str:
            v = [fn(m) for m in ms]
            return "-" if any(x is None for x in v) else f"{np.mean(v):.3g}"

        ok = "-" if over else ("pass" if all(all(c.ok for c in check_expect(m, p.expect))
                                             for m in ms) else "FAIL")
        print(f"| {label} | {p.controller.kind} | {mean(lambda m: m.catch_up_s)} "
              f"| {mean(lambda m: _worst(m.steady_rms_px))} | {mean(lambda m: _worst(m.steady_max_px))} "
              f"| {mean(lambda m: _worst(m.effort_rms_mm_s))} | {mean(lambda m: _worst(m.chatter_mm_s2))} "
              f"| {ok} |")


if __name__ == "__main__":
    main()
