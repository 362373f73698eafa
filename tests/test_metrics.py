"""Metrics on hand-made traces whose answers are known."""

from __future__ import annotations

import numpy as np
import pytest

from handeye_core.metrics import check_expect, compute_metrics
from handeye_core.params import ExpectParams, MetricsParams
from handeye_core.trace import COLUMNS, INDEX, Trace


def _trace(t, ex, ey, ux, uy) -> Trace:
    data = np.zeros((len(t), len(COLUMNS)))
    data[:, INDEX["t"]] = t
    data[:, INDEX["p_x"]] = ex  # targets stay 0, so p is the error
    data[:, INDEX["p_y"]] = ey
    data[:, INDEX["u_x"]] = ux
    data[:, INDEX["u_y"]] = uy
    return Trace(data)


def test_known_values():
    t = np.arange(0, 20, 0.01)
    ex = np.where(t < 3, 50.0, 2.0 * np.sin(2 * np.pi * t))  # RMS of A sin = A / sqrt 2
    ey = np.where(t < 5, -30.0, 1.0)
    ux = 3.0 * np.ones_like(t)
    uy = np.where(np.arange(len(t)) % 2 == 0, 1.0, -1.0)  # flips every step
    m = compute_metrics(_trace(t, ex, ey, ux, uy), MetricsParams(catch_px=10, settle_s=10), "finished")
    assert m.catch_up_s == pytest.approx(5.0)
    assert m.steady_rms_px[0] == pytest.approx(2 / np.sqrt(2), rel=1e-3)
    assert m.steady_rms_px[1] == pytest.approx(1.0)
    assert m.steady_max_px[0] == pytest.approx(2.0, rel=1e-3)
    assert m.effort_rms_mm_s == pytest.approx((3.0, 1.0))
    assert m.effort_max_mm_s == pytest.approx((3.0, 1.0))
    # Total variation per second: 0 for a constant, 2 per step for a +-1 flip.
    duration = t[-1] - t[0]
    assert m.chatter_mm_s2 == pytest.approx((0.0, 2.0 * (len(t) - 1) / duration))
    assert m.final_error_px == pytest.approx(np.hypot(ex[-1], ey[-1]))


def test_never_caught_and_short_runs_are_none_not_nan():
    t = np.arange(0, 5, 0.01)
    m = compute_metrics(_trace(t, 100 + 0 * t, 0 * t, 0 * t, 0 * t), MetricsParams(), "finished")
    assert m.catch_up_s is None
    assert m.steady_rms_px == (None, None)  # run shorter than settle_s
    check = {c.name: c for c in check_expect(m, ExpectParams(max_catch_up_s=3.0))}
    assert not check["max_catch_up_s"].ok


def test_diverged_run_reports_no_error_numbers():
    t = np.arange(0, 1, 0.01)
    m = compute_metrics(_trace(t, t, t, t, t), MetricsParams(), "diverged", 0.99, "boom")
    assert m.diverged and m.diverged_at_s == 0.99 and m.diverge_reason == "boom"
    assert m.steady_rms_px == (None, None) and m.effort_rms_mm_s == (None, None)
    checks = check_expect(m, ExpectParams(max_steady_rms_px=1.0))
    assert [c.ok for c in checks] == [False]
    assert check_expect(m, ExpectParams(diverges=True))[0].ok


def test_duration_is_the_simulated_time_covered() -> None:
    """A run of T s at dt covers T s: T / dt frames, each held for dt (not the t of its last row).
    Single runs and the batch engine agree; a reached run covers the time up to its event."""
    from handeye_core.batch import run_batch
    from handeye_core.presets import load_builtin
    from handeye_core.sim import Simulation

    p = load_builtin("paper-simulation", {"scenario.duration_s": 2.0})
    m = Simulation(p).run().metrics
    assert m.status == "finished" and m.steps == round(2.0 / p.frame_dt_s)
    assert m.duration_s == pytest.approx(m.steps * p.frame_dt_s, abs=1e-9)
    assert m.duration_s == pytest.approx(2.0, abs=1e-9)
    b = run_batch([p]).metrics[0]
    assert b.duration_s == pytest.approx(2.0, abs=1e-9) and b.steps == m.steps
    r = Simulation(load_builtin("paper-experiment")).run().metrics
    assert r.status == "reached" and r.duration_s == pytest.approx(r.reach_s, abs=1e-9)


# -- the step task's one rule (docs/command-line.md, "Traces and metrics"): reached = caught up, error now measured ----------
def _steps(reach_px: float = 10.0) -> "ScenarioParams":
    from handeye_core.params import ScenarioParams

    return ScenarioParams.model_validate({"kind": "steps", "steps": {"reach_px": reach_px}})


def _noisy_step_trace() -> Trace:
    """True error under catch_px (10) from t = 1.0 s, measured error (true + 8 px of noise on x)
    under reach_px (10) only from t = 2.0 s: the two rules give different answers."""
    t = np.arange(0.0, 3.0, 0.5)  # 0, 0.5, ..., 2.5
    data = np.zeros((len(t), len(COLUMNS)))
    data[:, INDEX["t"]] = t
    data[:, INDEX["p_ref_x"]] = data[:, INDEX["p_ref_y"]] = 100.0
    true_e = np.array([40.0, 20.0, 6.0, 4.0, 1.0, 1.0])  # x error; y error 0
    noise = np.array([0.0, 0.0, 8.0, 8.0, 3.0, 3.0])  # measured x error = true + noise
    data[:, INDEX["p_x"]] = 100.0 + true_e
    data[:, INDEX["p_y"]] = 100.0
    data[:, INDEX["pm_x"]] = 100.0 + true_e + noise  # 40, 20, 14, 12, 4, 4
    data[:, INDEX["pm_y"]] = 100.0
    return Trace(data)


def test_a_step_task_catches_up_when_it_is_reached_not_by_catch_px() -> None:
    from handeye_core.metrics import catch_up_by_rule

    trace = _noisy_step_trace()
    params = MetricsParams(catch_px=10.0, settle_s=10.0)
    # By the definition: the first measured |pm - p*| under 10 px is at t = 2.0 s (4 px); the
    # kernel stops there, so the run "reached" at 2.0 s. Catch-up follows it, not the true
    # error's 1.0 s; not reached yet: no catch-up, although the true error is under catch_px.
    reached = compute_metrics(trace, params, "reached", 2.0, scenario=_steps())
    assert reached.catch_up_s == 2.0 == reached.reach_s
    running = compute_metrics(trace, params, "running", scenario=_steps())
    assert running.catch_up_s is None
    # Any other task (or a step task that never stops: reach_px = 0) keeps the catch_px rule.
    for scenario in (None, _steps(0.0)):
        assert compute_metrics(trace, params, "finished", scenario=scenario).catch_up_s == 1.0
    assert catch_up_by_rule(_steps(), 1.0, "finished", None) is None
    assert catch_up_by_rule(_steps(0.0), 1.0, "finished", None) == 1.0


def test_error_now_of_a_step_task_is_the_measured_error_the_stop_rule_tests() -> None:
    from handeye_core.metrics import error_now_px
    from handeye_core.params import ScenarioParams

    rows = _noisy_step_trace().data
    assert error_now_px(_steps(), rows[-1]) == pytest.approx(4.0)  # |pm - p*|: 1 + 3 px
    assert error_now_px(_steps(), rows[2]) == pytest.approx(14.0)
    assert error_now_px(ScenarioParams(), rows[-1]) == pytest.approx(1.0)  # circle: true |e|
    assert error_now_px(_steps(), None) is None


def test_a_headless_step_run_reports_its_catch_up_by_the_rule() -> None:
    from handeye_core.presets import load_builtin
    from handeye_core.sim import Simulation

    preset = load_builtin("paper-experiment")
    result = Simulation(preset).run()
    tr, steps = result.trace, preset.scenario.steps
    measured = np.hypot(tr["pm_x"] - tr["p_ref_x"], tr["pm_y"] - tr["p_ref_y"])
    on_last = tr["t"] >= steps.waypoints[-1].t_s - 1e-12
    hit = (measured < steps.reach_px) & on_last
    assert hit.any()
    first = float(tr["t"][np.argmax(hit)])  # the rule's definition, from the trace's columns
    m = result.metrics
    assert m.status == "reached" and m.reach_s == first and m.catch_up_s == first
    assert float(tr["t"][-1]) == first  # the run stopped at that frame


def test_running_metrics_over_chunks_equal_the_whole_trace_oracle() -> None:
    """Folded in uneven chunks, the running sums give compute_metrics' figures of the whole
    trace."""
    from handeye_core.metrics import RunningMetrics
    from handeye_core.presets import load_builtin
    from handeye_core.sim import Simulation

    p = load_builtin("paper-simulation", {"scenario.duration_s": 3.0, "metrics.settle_s": 1.0})
    rows = Simulation(p, record=True).advance(3000)
    oracle = compute_metrics(Trace.from_rows([tuple(x) for x in rows]), p.metrics, "running")
    acc = RunningMetrics(p.metrics)
    for part in np.array_split(rows, [1, 7, 300, 301, 2200]):
        acc.add(part)
    got = acc.summary("running")
    assert got is not None and got.steps == oracle.steps
    assert got.catch_up_s == oracle.catch_up_s
    for name in ("steady_rms_px", "steady_max_px", "effort_rms_mm_s", "effort_max_mm_s",
                 "chatter_mm_s2"):
        assert getattr(got, name) == pytest.approx(getattr(oracle, name), rel=1e-9), name
    assert got.final_error_px == pytest.approx(oracle.final_error_px, rel=1e-12)
    assert RunningMetrics(p.metrics).summary("running") is None
