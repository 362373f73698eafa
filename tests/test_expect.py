"""The [expect] a saved preset carries: measured by a headless run, with the stated margin."""

from __future__ import annotations

import pytest

from handeye_core import expect as E
from handeye_core import presets
from handeye_core.metrics import check_expect
from handeye_core.sim import Simulation
from helpers import preset_with


@pytest.mark.parametrize("measured,want", [(1.0, 1.25), (7.441, 9.31), (0.0, 0.1), (374.47, 469.0)])
def test_a_limit_is_the_measured_value_plus_the_margin_rounded_up(measured, want):
    name = "max_catch_up_s" if measured < 10 else "max_chatter_mm_s2"
    assert E.limit(name, measured) == pytest.approx(want)
    assert E.limit(name, measured) >= measured * (1 + E.MARGIN)


def test_the_measured_expect_passes_validation_of_a_changed_preset(paper):
    # The paper's gains with k0 = 150: the built-in's own [expect] no longer fits.
    p = preset_with(paper, controller__x={"k0": 150.0}, controller__y={"k0": 150.0},
                    scenario={"duration_s": 20.0})
    measured = E.measure(p)
    saved = E.with_expect(p, measured.expect)
    metrics = Simulation(saved).run().metrics  # a separate run, as validate makes it
    checks = check_expect(metrics, saved.expect)
    assert [c.name for c in checks] == ["diverges", "max_catch_up_s", "max_steady_rms_px",
                                        "max_steady_max_px", "max_chatter_mm_s2",
                                        "max_command_peak_mm_s"]
    assert all(c.ok for c in checks), checks
    for c in checks[1:]:  # each limit is the value + 25 %, rounded up to 3 digits
        assert c.value * 1.25 <= c.limit <= c.value * 1.25 * 1.01 + E.FLOORS[c.name]
    assert "measured on save" in measured.comment and "+ 25%" in measured.comment


def test_a_diverging_preset_is_saved_as_expected_to_diverge(paper):
    p = preset_with(paper, controller__x={"j_hat": -0.9}, scenario={"duration_s": 5.0})
    measured = E.measure(p)
    assert measured.expect.diverges and measured.expect.max_catch_up_s is None
    assert all(c.ok for c in check_expect(Simulation(p).run().metrics, measured.expect))


def test_a_run_shorter_than_the_settle_time_checks_no_steady_limits(paper):
    p = preset_with(paper, scenario={"duration_s": 8.0})
    measured = E.measure(p)
    assert measured.expect.max_steady_rms_px is None and measured.expect.max_steady_max_px is None
    assert "steady RMS: not defined by this run, not checked" in measured.comment


def test_a_run_too_long_to_measure_is_refused_with_its_size(paper):
    p = preset_with(paper, scenario={"duration_s": 36000.0})
    with pytest.raises(ValueError, match="36,000,000 steps"):
        E.measure(p)


def test_the_comment_and_expect_round_trip_through_a_file(tmp_path, paper):
    p = preset_with(paper, scenario={"duration_s": 12.0})
    measured = E.measure(p)
    path = tmp_path / "mine.toml"
    presets.save(E.with_expect(p, measured.expect), path, measured.comment)
    text = path.read_text()
    assert "# [expect] measured on save" in text
    assert presets.load(path).expect == measured.expect


def test_every_expect_key_is_checked_against_one_metric():
    """check_expect and the measurement on save read the same table: one value per [expect]
    key (all of ExpectParams but diverges), and each key measured on save is one of them."""
    from handeye_core.metrics import Metrics, expect_values
    from handeye_core.params import ExpectParams

    values = expect_values(Metrics(status="finished", duration_s=1.0, steps=1))
    assert set(values) == set(ExpectParams.model_fields) - {"diverges"}
    assert set(E.FLOORS) <= set(values)
