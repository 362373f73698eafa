"""Robust tuning over camera poses (handeye_core.robust, `tune --over-poses`): the aggregate against
a hand computation from `study robustness`'s CSV, the active set's reported cost against an
independent full-grid study of the returned gains, determinism (twice in-process, and on a
2-worker cluster), the penalty's order, and every bad input refused in one line with exit 2."""

from __future__ import annotations

import csv
import io
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from app.cli.main import main
from handeye_core import presets
from handeye_core.robust import (Aggregate, PoseEvaluator, cvar_count, parse_aggregate, penalty,
                                 pose_grid, pose_run_cost, robust_tune)
from handeye_core.metrics import Metrics
from handeye_core.study import StudyPreset, StudySpec, run_study
from handeye_core.sweep import with_values
from handeye_core.tune import CostWeights, dims_for

KEYS = ("controller.*.k0", "controller.*.j_hat")
YAW, PITCH = "-30:30:3", "-20:20:2"
LENGTH = 2.5  # s: a 1.5 s steady window after settle_s = 1 s


@pytest.fixture(scope="module")
def base():
    # catches up in about 0.5 s at every pose of the small grid: every run has a cost
    return with_values(presets.load_builtin("experiment-gains-circle"),
                       {"metrics.settle_s": 1.0, "noise.seed": 7})


def _hand_cost(row: dict, w: CostWeights) -> float:
    """The tune's run cost (handeye_core/tune.py docstring) from one CSV row, by hand."""
    f = {k: float(v) for k, v in row.items() if k.endswith(("_x", "_y", "_s")) and v != ""}
    c = ((f["steady_rms_px_x"] + f["steady_rms_px_y"]) / 2 + w.catch * f["catch_up_s"]
         + w.effort * (f["effort_rms_mm_s_x"] + f["effort_rms_mm_s_y"]) / 2
         + w.chatter * (f["chatter_mm_s2_x"] + f["chatter_mm_s2_y"]) / 2)
    return min(c, w.fail)


def test_the_aggregates_equal_a_hand_computation_from_the_study_csv(base) -> None:
    seeds = [base.noise.seed, base.noise.seed + 1]  # the study's seeds: the preset's + 0, + 1
    spec = StudySpec([StudyPreset("p", base)], (-30.0, 0.0, 30.0), (-20.0, 20.0), None, 2, LENGTH)
    result, _ = run_study(spec)
    rows = list(csv.DictReader(io.StringIO(result.csv_text())))
    assert all(r["caught"] == "True" and r["in_view"] == "True" for r in rows)
    w = CostWeights()
    per_pose: dict[tuple[str, str], list[float]] = {}
    for r in rows:
        per_pose.setdefault((r["yaw_deg"], r["pitch_deg"]), []).append(_hand_cost(r, w))
    hand = sorted(sum(v) / len(v) for v in per_pose.values())
    grid = pose_grid(base, "-30:30:3", "-20:20:2", None, 2, LENGTH)
    # the preset's own gains (per axis: experiment-gains-circle's differ between x and y)
    ev = PoseEvaluator(grid, dims_for(("controller.x.k0", "controller.y.k0")), seeds, w)
    u = [(d.to_x(v) - d.lo) / (d.hi - d.lo) for d, v in
         zip(ev.dims, (base.controller.x.k0, base.controller.y.k0))]
    per = ev.costs(np.array([u]), list(range(len(grid.poses))))[0]
    assert sorted(per) == pytest.approx(hand, rel=1e-9)
    assert Aggregate("worst")(per) == pytest.approx(hand[-1], rel=1e-9)
    assert Aggregate("mean")(per) == pytest.approx(sum(hand) / 6, rel=1e-9)
    # cvar:0.5 of 6 poses: the mean of the worst ceil(0.5 * 6) = 3
    assert Aggregate("cvar", 0.5)(per) == pytest.approx(sum(hand[-3:]) / 3, rel=1e-9)
    assert Aggregate("cvar", 0.9)(per) == pytest.approx(hand[-1], rel=1e-9)


def test_cvar_counts_and_aggregate_parsing() -> None:
    assert [cvar_count(25, b) for b in (0.8, 0.5, 0.99, 0.01)] == [5, 13, 1, 25]
    assert parse_aggregate("cvar:0.8") == Aggregate("cvar", 0.8)
    assert parse_aggregate(" Worst ") == Aggregate("worst")
    for bad in ("cvar:1", "cvar:0", "cvar:-0.2", "cvar:x", "cvar:nan", "best", ""):
        with pytest.raises(presets.PresetError) as exc:
            parse_aggregate(bad)
        (problem,) = exc.value.found  # the field, for the command line and the dashboard to word
        assert (problem.field, problem.value, problem.flag) == ("aggregate", bad, "--aggregate")


def test_the_penalty_orders_failures_and_stays_finite() -> None:
    w = CostWeights()
    ok = Metrics("finished", 20.0, 20000, catch_up_s=1.0, steady_rms_px=(1.0, 2.0),
                 effort_rms_mm_s=(1.0, 1.0), chatter_mm_s2=(10.0, 10.0))
    near = Metrics("finished", 20.0, 20000, steady_rms_px=(12.0, 11.0), final_error_px=15.0)
    far = Metrics("finished", 20.0, 20000, steady_rms_px=(300.0, 200.0), final_error_px=400.0)
    late = Metrics("diverged", 20.0, 15000, diverged=True, diverged_at_s=15.0)
    early = Metrics("diverged", 20.0, 1000, diverged=True, diverged_at_s=1.0)
    costs = [pose_run_cost(m, w) for m in (ok, near, far, late, early, None)]
    assert costs == sorted(costs) and len(set(costs)) == 6
    assert all(math.isfinite(c) for c in costs)
    assert costs[0] < w.fail <= costs[1] < 2 * w.fail <= costs[3]
    assert penalty(None, w) == 4 * w.fail


def _study_worst(preset, seeds: list[int]) -> float:
    """The worst pose's cost of ``preset``, from an independent study of it (hand cost)."""
    spec = StudySpec([StudyPreset("p", with_values(preset, {"noise.seed": seeds[0]}))],
                     (-30.0, 0.0, 30.0), (-20.0, 20.0), None, len(seeds), LENGTH)
    result, _ = run_study(spec)
    per: dict[tuple, list[float]] = {}
    for r in csv.DictReader(io.StringIO(result.csv_text())):
        assert r["caught"] == "True"
        per.setdefault((r["yaw_deg"], r["pitch_deg"]), []).append(_hand_cost(r, CostWeights()))
    return max(sum(v) / len(v) for v in per.values())


def test_the_active_set_reports_the_full_grid_cost_of_the_gains_it_returns(base) -> None:
    grid = pose_grid(base, YAW, PITCH, None, 1, LENGTH)
    r = robust_tune(base, grid, KEYS, [base.noise.seed], budget_s=600, popsize=3,
                    max_generations=4, check_every=2, mode="active")
    robust = r.preset.meta.tuned.robust
    assert robust.evaluate == "active" and 1 < len(r.active) < len(grid.poses)
    assert robust.runs < (r.evaluations * len(grid.poses))  # the active set saved runs
    assert r.cost_after <= r.cost_before
    assert r.cost_after == pytest.approx(_study_worst(r.preset, [base.noise.seed]), rel=1e-9)
    assert robust.worst_steady_rms_px is not None and robust.caught == len(grid.poses)
    # Its own description names its base and what changed, not the base's own claim.
    desc = r.preset.meta.description
    assert desc.startswith("based on ") and "tuned over" in desc
    assert base.meta.description not in desc


def test_a_robust_tune_with_fixed_generations_is_deterministic(base) -> None:
    grid = pose_grid(base, YAW, PITCH, None, 1, LENGTH)
    runs = [robust_tune(base, grid, KEYS, [base.noise.seed], budget_s=600, popsize=3,
                        max_generations=3, check_every=2) for _ in range(2)]
    assert runs[0].values == runs[1].values and runs[0].cost_after == runs[1].cost_after
    assert runs[0].history == [] or [c for _, c in runs[0].history] == \
        [c for _, c in runs[1].history]


TUNE = ["tune", "experiment-gains-circle", "--over-poses", "--yaw", YAW, "--pitch", PITCH,
        "--gains", ",".join(KEYS), "--generations", "3", "--budget-s", "600", "--seeds", "1",
        "--duration", str(LENGTH), "--popsize", "3", "--check-every", "2",
        "--set", "metrics.settle_s=1"]


def _record(path: Path) -> dict:
    data = tomllib.loads(path.read_text())
    for volatile in ("elapsed_s", "stopped", "budget_s"):
        data["meta"]["tuned"].pop(volatile)
    return data


def test_the_cli_writes_the_provenance_and_a_measured_expect_and_a_cluster_agrees(
        tmp_path, capsys) -> None:
    pytest.importorskip("distributed")
    assert main([*TUNE, "--out", str(tmp_path / "a.toml")]) == 0
    text = (tmp_path / "a.toml").read_text()
    assert "measured" in text  # the [expect] comment: a fresh headless run at the nominal pose
    loaded = presets.load(tmp_path / "a.toml")
    robust = loaded.meta.tuned.robust
    assert robust.yaw_deg == (-30.0, 0.0, 30.0) and robust.pitch_deg == (-20.0, 20.0)
    assert (robust.aggregate, robust.optimiser, robust.generations) == ("worst", "cmaes", 3)
    assert loaded.meta.tuned.seeds == (1,) and robust.median_steady_rms_px is not None
    assert loaded.expect.max_steady_rms_px is not None
    assert main([*TUNE, "--out", str(tmp_path / "b.toml"), "--workers", "2",
                 "--chunk-size", "2"]) == 0
    assert _record(tmp_path / "a.toml") == _record(tmp_path / "b.toml")


@pytest.mark.parametrize("args, words", [
    (["--yaw", "-40:40:0"], "1 <= N"),
    (["--pitch", ""], "A:B:N"),
    (["--aggregate", "cvar:1.5"], "(0, 1)"),
    (["--aggregate", "cvar:0"], "(0, 1)"),
    (["--aggregate", "median"], "unknown aggregate"),
    (["--set", "scenario.circle.radius_px=400"], "out of view"),
    (["--yaw", "-40:40:41", "--pitch", "-40:40:41", "--seeds", "3"], "--max-runs"),
    (["--max-runs", "10"], "exceeds the limit of 10"),
])
def test_bad_input_is_one_line_exit_2_and_nothing_is_written(tmp_path, capsys, args,
                                                             words) -> None:
    out = tmp_path / "t.toml"
    assert main(["tune", "paper-simulation", "--over-poses", *args, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and words in err[0], err
    assert not out.exists()


@pytest.mark.slow
def test_the_shipped_robust_preset_meets_its_targets_on_an_unseen_seed() -> None:
    """paper-simulation-robust over `study robustness`'s default grid on seed 0 (its tune used
    seed 1): caught at every in-view pose, its worst pose better than the worst of every other
    shipped preset, its nominal pose no worse than paper-simulation's."""
    from handeye_core.study import spec_from

    names = presets.builtin_names()
    assert "paper-simulation-robust" in names
    loaded = [(n, presets.load_builtin(n)) for n in names]
    tuned = dict(loaded)["paper-simulation-robust"]
    assert tuned.meta.tuned.seeds == (1,) and tuned.noise.seed == 0
    result, _ = run_study(spec_from(loaded))  # the defaults: 5 x 5 over +-40 deg, one seed
    maps = {m.name: m for m in result.maps()}
    s = maps["paper-simulation-robust"].summary()
    assert s["caught"] == s["in_view"] == 25
    others = {n: m.summary()["worst_steady_rms_px"] for n, m in maps.items()
              if n != "paper-simulation-robust"}
    print(f"worst steady RMS: robust {s['worst_steady_rms_px']:.3g} px; others {others}")
    assert all(s["worst_steady_rms_px"] < w for w in others.values() if w is not None)
    nominal = {n: m.rms[0, 2, 2] for n, m in maps.items()}  # pitch 0, yaw 0
    assert nominal["paper-simulation-robust"] <= nominal["paper-simulation"]


def test_a_stopped_robust_tune_returns_the_best_checked_on_the_full_grid(base) -> None:
    """Ctrl-C / Stop: the progress callback asks to stop after the first generation; what comes
    back is a full-grid value of gains that were run on every pose (the independent study)."""
    grid = pose_grid(base, YAW, PITCH, None, 1, LENGTH)
    r = robust_tune(base, grid, KEYS, [base.noise.seed], budget_s=600,
                    progress=lambda p: p.generation >= 1)
    assert r.stopped and r.preset.meta.tuned.stopped and r.cost_after <= r.cost_before
    assert r.cost_after == pytest.approx(_study_worst(r.preset, [base.noise.seed]), rel=1e-9)


def test_a_robust_tune_keeps_the_speed_limit_on_every_pose(base) -> None:
    """The base commands 510-610 mm/s on the grid: over a 450 mm/s limit it is infeasible; the
    returned gains' independent study (every pose, the tuning seed) peaks under the limit."""
    from handeye_core.tune import TuneInfeasible, hard_limits

    limit = 450.0
    grid = pose_grid(base, YAW, PITCH, None, 1, LENGTH)
    spec = StudySpec([StudyPreset("p", base)], grid.spec.yaw, grid.spec.pitch, None, 1, LENGTH)
    assert max(r.metrics.command_peak_mm_s for r in run_study(spec)[0].rows) > limit
    r = robust_tune(base, grid, KEYS, [base.noise.seed], budget_s=600, popsize=3,
                    max_generations=4, check_every=2, limits=hard_limits(base, limit))
    assert r.preset.meta.tuned.max_speed_mm_s == limit
    tuned = with_values(r.preset, {"noise.seed": base.noise.seed})
    spec = StudySpec([StudyPreset("p", tuned)], grid.spec.yaw, grid.spec.pitch, None, 1, LENGTH)
    peaks = [row.metrics.command_peak_mm_s for row in run_study(spec)[0].rows]
    assert len(peaks) == len(grid.poses) and max(peaks) <= limit, peaks
    never = hard_limits(base, 0.001)
    with pytest.raises(TuneInfeasible) as exc:  # and an impossible one is refused
        robust_tune(base, grid, KEYS, [base.noise.seed], budget_s=600, popsize=3,
                    max_generations=1, limits=never)
    line = exc.value.line  # the core's words, no flag (the dashboard shows it as it is) ...
    assert "the speed limit 0.001 mm/s" in line and "pose yaw" in line and "--" not in line
    from app.cli.problems import cli_infeasible_line  # ... the command line adds its flags

    assert "relax --max-speed-mm-s 0.001 or --fov-margin-px" in cli_infeasible_line(line, never)


def test_the_over_poses_output_is_coherent(tmp_path, capsys) -> None:
    """The last progress line shows the figures of the result line, no NaN, the bar follows
    --generations (full at the last of 3 generations, far inside the 600 s budget), and the
    figures are rounded for people (no more than 4 significant digits)."""
    import re

    assert main([*TUNE, "--out", str(tmp_path / "a.toml")]) == 0
    err = capsys.readouterr().err
    frames = [f.strip() for f in re.split(r"[\r\n]", err) if f.strip().startswith("[")]
    assert frames and not any("nan" in f.lower() for f in err.splitlines())
    last = frames[-1]
    result = next(line for line in err.splitlines() if line.startswith("worst cost "))
    cost = re.search(r"worst cost (\S+ -> \S+)", last).group(1)
    assert result.startswith(f"worst cost {cost} after")
    assert last.startswith("[" + "#" * 24 + "]") and " gen   3 " in last
    for f in frames:  # generation g of 3 has at least g/3 of the bar
        g = int(re.search(r"gen +(\d+)", f).group(1))
        assert f[1:25].count("#") >= int(24 * g / 3)
    assert re.search(r"sets +(\d+)", last).group(1) in result  # the same count of sets
    numbers = re.findall(r"\d+\.\d+", err.split("\n", 1)[1])  # past the banner (the grid)
    assert all(len(n.replace(".", "").lstrip("0")) <= 4 for n in numbers), numbers
