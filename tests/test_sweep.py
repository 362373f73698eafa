"""Sweeps: grid parsing, output columns and shapes, rows against single runs."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest

from handeye_core.metrics import Metrics
from handeye_core.presets import PresetError, load_builtin
from handeye_core.sim import Simulation
from handeye_core.sweep import METRIC_COLUMNS, parse_grid, sweep, with_values


def test_parse_grid_linear_and_log() -> None:
    a = parse_grid("controller.x.k0=10:50:5")
    assert a.key == "controller.x.k0" and a.values == (10.0, 20.0, 30.0, 40.0, 50.0)
    b = parse_grid("controller.*.r=log:1:1000:4")
    assert b.log and np.allclose(b.values, [1.0, 10.0, 100.0, 1000.0])
    assert parse_grid("noise.sigma_px=2:9:1").values == (2.0,)


@pytest.mark.parametrize("spec", ["k0=1:2", "controller.x.k0", "x=a:b:3", "x=log:0:1:3",
                                  "x=1:2:0", "controller.x.*=1:2:2"])
def test_parse_grid_rejects(spec: str) -> None:
    with pytest.raises(PresetError):
        parse_grid(spec)


def test_metric_columns_cover_every_metric() -> None:
    d = Metrics(status="finished", duration_s=1.0, steps=1).to_dict()
    expected = []
    for name, value in d.items():
        if name in ("extra", "diverge_reason", "events"):  # events: a list per [[disturbance]]
            continue
        expected += [f"{name}_x", f"{name}_y"] if isinstance(value, list) else [name]
    assert list(METRIC_COLUMNS) == expected


def test_sweep_rows_columns_shapes_and_values(tmp_path) -> None:
    base = load_builtin("paper-simulation", overrides={"scenario.duration_s": 4.0,
                                                      "metrics.settle_s": 2.0})
    axes = [parse_grid("controller.*.k0=log:30:120:3"), parse_grid("controller.x.r=10:40:2")]
    result = sweep(base, axes, seeds=[4, 5])
    assert len(result.rows) == 3 * 2 * 2
    assert result.columns == ("controller.*.k0", "controller.x.r", "seed", *METRIC_COLUMNS)
    assert all(set(r) == set(result.columns) for r in result.rows)
    # row-major over the axes, seeds innermost
    assert [(r["controller.*.k0"], r["controller.x.r"], r["seed"]) for r in result.rows[:3]] == \
        [(30.0, 10.0, 4), (30.0, 10.0, 5), (30.0, 40.0, 4)]
    assert result.grid("steady_rms_px_x").shape == (3, 2)
    # a row is the single run of the same values
    row = result.rows[7]
    p = with_values(base, {"controller.*.k0": row["controller.*.k0"],
                           "controller.x.r": row["controller.x.r"], "noise.seed": row["seed"]})
    assert p.controller.x.k0 == p.controller.y.k0 == row["controller.*.k0"]
    m = Simulation(p).run().metrics
    assert math.isclose(row["steady_rms_px_x"], m.steady_rms_px[0], rel_tol=1e-9)
    assert math.isclose(row["chatter_mm_s2_y"], m.chatter_mm_s2[1], rel_tol=1e-9)
    # the seed-mean grid is the mean of the two seeds' rows
    g = result.grid("effort_rms_mm_s_x")
    pair = [r["effort_rms_mm_s_x"] for r in result.rows[:2]]
    assert g[0, 0] == pytest.approx(np.mean(pair))

    out = tmp_path / "s.csv"
    result.write_csv(out)
    with out.open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 12 and list(rows[0]) == list(result.columns)
    assert rows[0]["reach_s"] == ""  # undefined metrics are empty cells


def test_sweep_of_a_diverging_range_keeps_every_row() -> None:
    base = load_builtin("paper-simulation", overrides={"scenario.duration_s": 2.0})
    result = sweep(base, [parse_grid("controller.x.j_hat=-0.5:0.9:2")])
    assert [r["diverged"] for r in result.rows] == [True, False]
    assert np.isnan(result.grid("effort_rms_mm_s_x")[0])


def test_sweep_can_be_stopped() -> None:
    base = load_builtin("paper-simulation", overrides={"scenario.duration_s": 5.0})
    result = sweep(base, [parse_grid("controller.x.k0=40:80:3")], progress=lambda f: f > 0.3)
    assert result.stopped
    assert all(r["status"] == "running" for r in result.rows)


def test_noise_seed_can_be_a_grid_axis() -> None:
    """Each point runs with its own seed (the finding: every row had seed 0 and equal metrics)."""
    base = load_builtin("paper-simulation", overrides={"scenario.duration_s": 2.0})
    result = sweep(base, [parse_grid("noise.seed=0:2:3")])
    assert [r["noise.seed"] for r in result.rows] == [0.0, 1.0, 2.0] and "seed" not in result.columns
    finals = {r["final_error_px"] for r in result.rows}
    assert len(finals) == 3  # different noise, different runs
    single = Simulation(with_values(base, {"noise.seed": 2})).run().metrics
    assert result.rows[2]["final_error_px"] == pytest.approx(single.final_error_px, rel=1e-9)


def test_noise_seed_axis_conflicts_with_several_seeds() -> None:
    base = load_builtin("paper-simulation", overrides={"scenario.duration_s": 1.0})
    with pytest.raises(PresetError, match="conflicts with 2 seeds"):
        sweep(base, [parse_grid("noise.seed=0:2:3")], seeds=[0, 1])


def test_iter_sweep_yields_chunks_lazily() -> None:
    """A grid far too big to build is consumed one chunk at a time, in grid order."""
    import itertools

    from handeye_core.sweep import count_runs, iter_sweep

    base = load_builtin("paper-simulation", overrides={"scenario.duration_s": 0.01})
    axes = [parse_grid("controller.x.k0=10:100:100000"), parse_grid("controller.y.k0=10:100:100000")]
    assert count_runs(axes, [0]) == 10**10
    first = list(itertools.islice(iter_sweep(base, axes, chunk=8), 8))
    assert [r.point for r in first[:2]] == [(10.0, 10.0), (10.0, axes[1].values[1])]
    assert all(r.metrics.status != "running" and r.seed == base.noise.seed for r in first)
