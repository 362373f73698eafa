"""Tuning: the cost definition, the search space, and that a small search improves the cost."""

from __future__ import annotations

import math

import pytest

from handeye_core.batch import run_batch
from handeye_core.metrics import Metrics
from handeye_core.params import AxisGains, field_info
from handeye_core.presets import PresetError, dumps, load_builtin, loads
from handeye_core.tune import CostWeights, dims_for, run_cost, tune


def test_run_cost_is_the_documented_sum() -> None:
    m = Metrics(status="finished", duration_s=30.0, steps=3, catch_up_s=2.0,
                steady_rms_px=(1.0, 3.0), effort_rms_mm_s=(10.0, 30.0),
                chatter_mm_s2=(100.0, 300.0))
    w = CostWeights(catch=0.1, effort=0.01, chatter=0.001, late=5.0, max_catch_up_s=1.5)
    assert run_cost(m, w) == pytest.approx(2.0 + 0.2 + 0.2 + 0.2 + 5.0 * 0.5)
    diverged = Metrics(status="diverged", duration_s=0.1, steps=3, diverged=True)
    assert run_cost(diverged, w) == w.fail


def test_search_box_comes_from_the_models() -> None:
    k0, alpha = dims_for(["controller.*.k0", "controller.x.alpha"])
    ui = field_info(AxisGains, "k0")["ui"]
    assert ui["log"] and (k0.lo, k0.hi) == (math.log10(ui["min"]), math.log10(ui["max"]))
    ua = field_info(AxisGains, "alpha")["ui"]
    assert not alpha.log and (alpha.lo, alpha.hi) == (ua["min"], ua["max"])
    with pytest.raises(PresetError):
        dims_for(["controller.x.nope"])
    with pytest.raises(PresetError):
        dims_for(["scenario.kind"])


def test_tune_improves_the_cost_and_records_provenance() -> None:
    base = load_builtin("paper-simulation")
    seeds = (1, 2)
    gens = []
    result = tune(base, ["controller.*.k0", "controller.*.r", "controller.*.b2"], seeds,
                  budget_s=1e6, duration_s=12.0, popsize=3, base_name="paper-simulation",
                  progress=lambda p: gens.append(p.generation) or p.generation >= 4)
    assert result.cost_after < result.cost_before
    assert result.stopped
    # the reported cost is the cost of the written preset, re-evaluated independently
    w = CostWeights(max_catch_up_s=None)
    tuned = loads(dumps(result.preset))
    short = [tuned.model_copy(update={
        "scenario": tuned.scenario.model_copy(update={"duration_s": 12.0}),
        "noise": tuned.noise.model_copy(update={"seed": s})}) for s in seeds]
    costs = [run_cost(m, w) for m in run_batch(short).metrics]
    assert sum(costs) / len(costs) <= result.cost_after + 1e-9  # the late term only adds
    meta = tuned.meta.tuned
    assert meta is not None and meta.base == "paper-simulation" and meta.seeds == seeds
    assert meta.cost_before == pytest.approx(result.cost_before)
    assert meta.cost_after == pytest.approx(result.cost_after)
    assert tuned.controller.x.k0 == tuned.controller.y.k0 == result.values["controller.*.k0"]
    assert tuned.noise.seed == base.noise.seed


def test_default_seeds_are_the_tuning_seeds_of_the_preset() -> None:
    """tune() without seeds averages over tuning_seeds(base): the preset's own seed stays unseen."""
    from handeye_core.presets import load_builtin
    from handeye_core.tune import tune, tuning_seeds

    base = load_builtin("paper-simulation", overrides={"noise.seed": 5})
    result = tune(base, keys=["controller.*.k0"], budget_s=0.01, duration_s=12.0)
    assert list(result.preset.meta.tuned.seeds) == tuning_seeds(base, 3) == [6, 7, 8]
    assert result.preset.noise.seed == 5


def test_the_kinds_tune_accepts_are_the_laws_whose_parameters_are_the_axis_gains():
    """AXIS_GAIN_KINDS comes from the registry's axis_gains flag; it must name exactly the laws
    whose parameter model is the per-axis table of GAIN_NAMES (what DEFAULT_GAINS varies)."""
    from handeye_core.controllers import CONTROLLERS
    from handeye_core.params import GAIN_NAMES
    from handeye_core.tune import AXIS_GAIN_KINDS

    assert AXIS_GAIN_KINDS == tuple(k for k, law in CONTROLLERS.items()
                                    if set(law.model.model_fields) == set(GAIN_NAMES))
    assert AXIS_GAIN_KINDS  # the paper's ADRC is one


def test_the_hard_limits_rank_every_infeasible_set_behind_every_feasible_one() -> None:
    """The violation is 0 within the limits and the fraction by which a limit is exceeded
    otherwise; any set with a run out of them costs more than the worst feasible set (a failed
    run, and the robust tune's largest penalty, 4 fail), ordered by its violation."""
    from handeye_core.tune import HardLimits, set_cost

    limits = HardLimits(max_speed_mm_s=100.0, fov_margin_px=10.0, fov_half_px=(281.0, 246.0))

    def run(peak: float, px: tuple[float, float]) -> Metrics:
        return Metrics(status="finished", duration_s=1.0, steps=1, command_peak_mm_s=peak,
                       image_peak_px=px)

    assert limits.violation(run(100.0, (281.0, 246.0))) == 0.0  # on the limits: within
    assert limits.violation(run(200.0, (10.0, 10.0))) == pytest.approx(1.0)  # twice the speed
    assert limits.violation(run(50.0, (10.0, 369.0))) == pytest.approx(0.5)  # |p_y| 1.5 x
    both = limits.violation(run(200.0, (10.0, 369.0)))
    assert both == pytest.approx(1.5) and "peak command 200" in limits.breaches(run(200, (0, 369)))
    diverged = Metrics("diverged", 1.0, 1, diverged=True)
    assert limits.violation(diverged) > both and limits.violation(None) > both
    worst_feasible = 4 * CostWeights().fail
    assert set_cost([worst_feasible], [0.0]) < set_cost([0.0], [1e-9]) \
        < set_cost([0.0, 0.0], [0.0, 1.0]) < set_cost([0.0], [1.5])
    assert HardLimits().violation(diverged) == 0.0  # no limits: a diverged run is only a fail
