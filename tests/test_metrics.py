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
