"""The PID law (handeye_core/laws/pid.py): a law written as one module, checked against an
independent discrete PID (python-control), a closed-loop property of the equations, the kernel
(step API and C export, bit for bit) and every job that reads the law (tune, sweep, dashboard).

The interpreted twin is checked against the compiled kernel for every law of the registry, this
one included, in tests/test_interpret.py; the kernel's dispatch in tests/test_controllers.py.
"""

from __future__ import annotations

import math
from pathlib import Path

import control
import numpy as np
import pytest

from handeye_core import laws, params, presets
from handeye_core.controller import Controller
from handeye_core.controllers import CONTROLLERS, LawRunner
from handeye_core.errors import PresetError
from handeye_core.export import exportable_kinds
from handeye_core.sim import simulate
from tests.helpers import recorded_run
from tests.test_export import COMMANDED, GIVEN, _library, needs_cc

GAINS = {"kp": 4.0, "ki": 20.0, "kd": 0.01, "tf_s": 0.05, "j_hat": 0.5}


def _pid(**gains: float) -> dict:
    """Overrides of paper-simulation for a PID with these gains on both axes."""
    over: dict = {"controller.kind": "pid"}
    for axis in "xy":
        over.update({f"controller.pid.{axis}.{k}": v for k, v in {**GAINS, **gains}.items()})
    return over


def test_the_law_comes_from_its_module_alone() -> None:
    """One module in laws/ makes the kind, its table, its compiled law, its C and its tune keys."""
    from handeye_core.laws import pid

    assert laws.MODULES["pid"] is pid and "pid" in laws.KINDS
    assert params.ControllerParams.model_fields["pid"].annotation is pid.PidParams
    law = CONTROLLERS["pid"]
    assert law.law_id == laws.KINDS.index("pid") and law.model is pid.PidParams
    assert law.c is pid.C and "pid" in exportable_kinds()
    assert law.tunable and law.tune == pid.FACTS.tune
    assert presets.load_builtin("pid-circle").controller.kind == "pid"


def _discrete_pid(g: dict, T: float) -> control.TransferFunction:
    """u/e of the PID of the module docstring as python-control transfer functions in z."""
    z = control.TransferFunction.z
    integral = g["ki"] * T * z / (z - 1)
    derivative = g["kd"] * (z - 1) / ((g["tf_s"] + T) * z - g["tf_s"])
    return (g["kp"] + integral + derivative) / g["j_hat"]


@pytest.mark.parametrize("gains", [GAINS, {**GAINS, "tf_s": 0.0, "kd": 0.002},
                                   {**GAINS, "ki": 0.0, "j_hat": -1.3}])
def test_the_law_is_python_controls_discrete_pid(gains: dict) -> None:
    """Fed an error sequence (a moving target, a still measurement), the law commands what
    python-control's simulation of the discrete PID u/e = (Kp + Ki T z/(z-1) + Kd (z-1) /
    ((Tf+T) z - Tf)) / Ĵ gives from rest."""
    preset = presets.load_builtin("paper-simulation", overrides=_pid(**gains))
    T = preset.frame_dt_s
    rng = np.random.default_rng(1)
    e = np.cumsum(rng.normal(0.0, 2.0, 400)) + 20.0 * np.sin(np.arange(400) * 0.05)
    run = LawRunner(preset)
    run.reset(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1500.0)  # at rest: e_{-1} = 0
    u = np.array([run.update(ek, -ek, 0.0, 0.0, 0.0, 0.0, 1500.0) for ek in e])
    want = control.forced_response(_discrete_pid(gains, T), T=np.arange(len(e)) * T, U=e).outputs
    np.testing.assert_allclose(u[:, 0], want, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(u[:, 1], -want, rtol=1e-9, atol=1e-9)


def test_proportional_alone_on_a_known_jacobian_decays_by_one_minus_kp_t() -> None:
    """On the plant p_{k+1} = p_k + T J u_k with Ĵ = J and a still target, Kp alone gives
    e_{k+1} = (1 - Kp T) e_k (the closed loop of the module docstring)."""
    J, kp = 0.62, 7.0
    preset = presets.load_builtin("paper-simulation",
                                  overrides=_pid(kp=kp, ki=0.0, kd=0.0, j_hat=J))
    T = preset.frame_dt_s
    run = LawRunner(preset)
    p, ref = np.array([40.0, -25.0]), np.array([0.0, 10.0])
    run.reset(*p, *ref, 0.0, 0.0, 1500.0)
    errors = []
    for _ in range(200):
        u = np.array(run.update(*ref, *p, 0.0, 0.0, 1500.0))
        p = p + T * J * u
        errors.append(ref - p)
    ratio = np.array(errors[1:]) / np.array(errors[:-1])
    np.testing.assert_allclose(ratio, 1.0 - kp * T, rtol=1e-9)


def test_integral_action_removes_the_error_a_constant_disturbance_leaves() -> None:
    """A constant input disturbance (the hand pushed at 20 mm/s) on a still target: the
    proportional law keeps an error of about J d / Kp px, the PI law brings it to 0."""
    still = {"scenario.circle.rate_rad_s": 0.0, "scenario.duration_s": 12.0, "noise.sigma_px": 0.0,
             "metrics.settle_s": 8.0}
    push = presets.load_builtin("pid-circle").model_dump()
    push["disturbance"] = [{"kind": "input", "t0_s": 4.0, "amplitude_mm_s": [0.0, 20.0, 0.0]}]
    base = presets.preset_from_dict(presets.apply_overrides(push, still, "test"))
    p_only = presets.preset_from_dict(presets.apply_overrides(
        base.model_dump(), {"controller.pid.x.ki": 0.0, "controller.pid.y.ki": 0.0}, "test"))
    with_i, without = simulate(base).metrics, simulate(p_only).metrics
    # robot y is image x (robot.axis_map): J11 of this camera is about 0.44-0.58 px/mm
    lag = without.steady_max_px[0]
    assert 0.44 * 20.0 / 4.0 * 0.8 < lag < 0.58 * 20.0 / 4.0 * 1.2
    assert with_i.steady_max_px[0] < 0.05 * lag


def test_the_anti_windup_keeps_the_integral_to_what_was_applied() -> None:
    """A target 150 px away, still, under a tight speed limit (about 7 s to get there): fed the
    applied command (feed_applied) the PID overshoots far less than fed its own, whose integral
    winds up while the command is cut."""
    over = {"scenario.circle.rate_rad_s": 0.0, "scenario.duration_s": 20.0,
            "robot.speed_limit_mm_s": 40.0, "noise.sigma_px": 0.0}

    def overshoot(feed: bool) -> float:
        preset = presets.load_builtin("pid-circle",
                                      overrides={**over, "controller.feed_applied": feed})
        data = simulate(preset).trace.data
        from handeye_core.trace import INDEX

        e = data[:, INDEX["p_ref_x"]] - data[:, INDEX["p_x"]]
        return float(-e.min())  # the target is at +150 px: past it is e < 0

    fed, own = overshoot(True), overshoot(False)
    assert fed < 0.25 * own and own > 10.0


@pytest.mark.parametrize("over", [{}, {"camera.frame_period_s": 0.02, "camera.delay_frames": 1,
                                       "scenario.duration_s": 20.0},
                                  {"robot.speed_limit_mm_s": 30.0, "scenario.duration_s": 12.0}],
                         ids=["1ms", "20ms-delay", "limited"])
def test_the_step_api_gives_the_kernels_commands_bit_for_bit(over: dict) -> None:
    preset, rows = recorded_run("pid-circle", over)
    ctl = Controller(preset)
    given = rows[:, GIVEN].tolist()
    ctl.reset(given[0][:2])
    got = np.array([ctl.step((a, b), (c, d)) for a, b, c, d in given])
    assert np.array_equal(got, rows[:, COMMANDED])


@needs_cc
@pytest.mark.parametrize("over", [{}, {"robot.speed_limit_mm_s": 30.0, "scenario.duration_s": 12.0},
                                  {"robot.speed_limit_mm_s": 30.0, "scenario.duration_s": 12.0,
                                   "controller.feed_applied": False}],
                         ids=["1ms", "limited", "paper-loop"])
def test_the_c_controller_gives_the_runs_own_commands_bit_for_bit(over: dict,
                                                                   tmp_path: Path) -> None:
    preset, rows = recorded_run("pid-circle", over)
    given = np.ascontiguousarray(rows[:, GIVEN])
    u = np.zeros((len(rows), 2))
    assert _library(preset, tmp_path).replay(len(rows), given.ctypes.data, u.ctypes.data) == 0
    assert np.array_equal(u, rows[:, COMMANDED])


@needs_cc
def test_the_c_limits_and_applied_equal_the_python_controllers(tmp_path: Path) -> None:
    preset, rows = recorded_run("pid-circle", {"scenario.duration_s": 4.0})
    n = len(rows)
    rng = np.random.default_rng(5)
    lims = np.column_stack([rng.uniform(20, 200, n), -rng.uniform(0, 80, n), rng.uniform(0, 80, n),
                            -rng.uniform(0, 80, n), rng.uniform(0, 80, n)])
    given = np.ascontiguousarray(rows[:, GIVEN])
    ctl = Controller(preset)
    ctl.reset(given[0, :2])
    want, applied = np.zeros((n, 2)), np.zeros((n, 2))
    for k in range(n):
        ctl.set_limits(lims[k, 0], lims[k, 1:])
        want[k] = ctl.step(given[k, :2], given[k, 2:])
        applied[k] = 0.8 * want[k]
        ctl.applied(applied[k])
    u = np.zeros((n, 2))
    lims, applied = np.ascontiguousarray(lims), np.ascontiguousarray(applied)
    assert _library(preset, tmp_path).replay_limited(n, given.ctypes.data, lims.ctypes.data,
                                                     applied.ctypes.data, u.ctypes.data) == 0
    assert np.array_equal(u, want)


def test_tune_varies_the_laws_own_gains_within_their_ranges() -> None:
    from handeye_core.tune import check_tune, default_keys, dims_for, tune

    base = presets.load_builtin("pid-circle", overrides={"metrics.settle_s": 1.0})
    check_tune(base, 2.0)
    keys = default_keys(base)
    assert keys == ("controller.pid.*.kp", "controller.pid.*.ki", "controller.pid.*.kd",
                    "controller.pid.*.tf_s")
    dims = dims_for(keys)
    kp = params.ControllerParams.model_fields["pid"].annotation.model_fields["x"].annotation
    ui = kp.model_fields["kp"].json_schema_extra["ui"]
    assert (dims[0].log, dims[0].to_value(dims[0].lo), dims[0].to_value(dims[0].hi)) == (
        True, pytest.approx(ui["min"]), pytest.approx(ui["max"]))
    result = tune(base, duration_s=2.0, seeds=[1], popsize=2, max_generations=1, budget_s=120.0)
    assert set(result.values) == set(keys)
    assert result.cost_after <= result.cost_before


def test_a_sweep_of_pid_gains_needs_a_pid_preset() -> None:
    from handeye_core.sweep import check_sweep, parse_grid

    grid = [parse_grid("controller.pid.*.kp=2:8:3")]
    check_sweep(presets.load_builtin("pid-circle"), grid, [0])
    with pytest.raises(PresetError, match=r"a sweep of controller\.pid\.\*\.kp needs a PID "
                                          r"preset .*got 'adrc'"):
        check_sweep(presets.load_builtin("paper-simulation"), grid, [0])
    with pytest.raises(PresetError, match="needs an ADRC preset"):
        check_sweep(presets.load_builtin("pid-circle"), [parse_grid("controller.*.k0=30:90:3")],
                    [0])


def test_the_dashboard_offers_links_and_tunes_the_pid() -> None:
    from app.gui.panels.gains import BASELINE_MODELS, linked_y
    from app.gui.panels.sweep import sweep_keys
    from app.gui.panels.tune import tune_keys

    assert BASELINE_MODELS["pid"] is CONTROLLERS["pid"].model
    preset = presets.load_builtin("pid-circle", overrides={"controller.pid.x.kp": 6.5})
    linked = linked_y(preset)
    assert linked["controller.pid.y.kp"] == 6.5 and linked["controller.pid.y.tf_s"] == 0.05
    assert tune_keys("kp, ki", tie=False, kind="pid") == (
        "controller.pid.x.kp", "controller.pid.x.ki", "controller.pid.y.kp", "controller.pid.y.ki")
    with pytest.raises(PresetError, match="'k0' of pid"):
        tune_keys("k0", tie=True, kind="pid")
    assert {"controller.pid.*.kp", "controller.pid.x.kd"} <= set(sweep_keys())


def test_the_margins_scale_its_jacobian_estimate() -> None:
    from handeye_core.margins import jhat_keys

    values, words = jhat_keys(presets.load_builtin("pid-circle"))
    assert values == {"controller.pid.x.j_hat": 0.5, "controller.pid.y.j_hat": 0.5}
    assert words == "controller.pid.x.j_hat and controller.pid.y.j_hat"


def test_a_zero_jacobian_estimate_is_refused_in_one_line() -> None:
    with pytest.raises(PresetError) as err:
        presets.load_builtin("pid-circle", overrides={"controller.pid.y.j_hat": 0.0})
    assert len(err.value.problems) == 1
    assert "controller.pid.y.j_hat" in err.value.problems[0] and "u = v / j_hat" in \
        err.value.problems[0]
    assert math.isfinite(presets.load_builtin("pid-circle").controller.pid.x.kp)


def test_the_tune_panel_asks_for_the_laws_own_gains(dash) -> None:
    """On a PID preset the dashboard's Tune panel tunes the PID's gains by name; on an IBVS
    preset it names the laws that have gains to tune."""
    dash.editor.replace(presets.load_builtin("pid-circle"), "pid-circle")
    t = dash.tune
    t.gains.value, t.tie.value, t.run_length.value = "kp, tf_s", True, 12.0
    assert t.request().keys == ("controller.pid.*.kp", "controller.pid.*.tf_s")
    t.gains.value = "all"
    assert t.request().keys == CONTROLLERS["pid"].tune
    dash.editor.replace(presets.load_builtin("ibvs-circle"), "ibvs-circle")
    with pytest.raises(PresetError, match="tune needs an ADRC preset .*PID"):
        t.request()
