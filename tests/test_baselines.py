"""Baseline controllers against properties of their own equations.

References: the closed-loop law de/dt = -λ e of IBVS with the true Jacobian (so log|e| falls at
rate λ), the secant property of Broyden/RLS on an exactly linear map, a first-order plant with a
constant injected disturbance written out here, and the closed-form camera Jacobian.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from handeye_core.camera import Camera
from handeye_core.controllers import LawRunner, law_module
from handeye_core.laws.ladrc import LadrcAxisGains
from handeye_core.params import Preset
from handeye_core.presets import load_builtin, preset_from_dict, to_dict
from handeye_core.sim import Simulation

LadrcAxis = law_module("ladrc").Axis
from handeye_core.trace import INDEX


def _preset(**overrides) -> Preset:
    data = to_dict(Preset())
    return preset_from_dict(data, "test", overrides)


@pytest.mark.parametrize("gain", [2.0, 6.0])
def test_ibvs_true_jacobian_converges_at_rate_lambda(gain: float) -> None:
    """No noise, still target: |e| decays as exp(-λ t) along a straight image line."""
    p = _preset(**{
        "controller.kind": "ibvs", "controller.ibvs.gain": gain,
        "scenario.kind": "steps", "scenario.duration_s": 1.5,
        "scenario.steps.waypoints": [{"t_s": 0.0, "x_px": 120.0, "y_px": -90.0}],
        "scenario.steps.reach_px": 0.0, "noise.sigma_px": 0.0,
    })
    tr = Simulation(p).run().trace
    t = tr["t"]
    ex, ey = tr["p_x"] - tr["p_ref_x"], tr["p_y"] - tr["p_ref_y"]
    sel = (t > 0.05) & (t < 1.4)
    slope = np.polyfit(t[sel], np.log(np.hypot(ex, ey)[sel]), 1)[0]
    # Explicit Euler at dt turns rate λ into -log(1 - λ dt) / dt = λ (1 + λ dt / 2 + ...).
    assert slope == pytest.approx(-gain, rel=0.01)
    # A straight line towards the target: the error keeps its direction.
    angle = np.arctan2(ey[sel], ex[sel])
    assert np.ptp(angle) < 1e-3


def _linear_broyden(forgetting: float, beta: float) -> tuple[LawRunner, np.ndarray, np.ndarray]:
    p = _preset(**{"controller.kind": "broyden", "controller.broyden.update_gain": beta,
                   "controller.broyden.min_step_mm": 1.0,
                   "controller.broyden.forgetting": forgetting,
                   "controller.broyden.rls_p0": 0.01})
    ctrl = LawRunner(p)
    j_true = np.array([[0.47, -0.09], [0.08, 0.51]])
    rng = np.random.default_rng(3)
    q = np.zeros(2)
    m = j_true @ q
    ctrl.reset(m[0], m[1], 0.0, 0.0, 0.0, q[0], q[1])  # axis_map (y, z): q = (W_y, W_z)
    errors = []
    for _ in range(200):
        q = q + rng.normal(0.0, 10.0, 2)  # persistent excitation: random 10 mm moves
        m = j_true @ q
        ctrl.update(0.0, 0.0, m[0], m[1], 0.0, q[0], q[1])
        errors.append(np.abs(_j(ctrl) - j_true).max())
    return ctrl, j_true, np.array(errors)


def _j(ctrl: LawRunner) -> np.ndarray:
    s = ctrl.state
    return np.array([[s["J11"], s["J12"]], [s["J21"], s["J22"]]])


@pytest.mark.parametrize("forgetting, beta", [(1.0, 1.0), (1.0, 0.3), (0.95, 1.0)])
def test_broyden_estimate_approaches_true_jacobian_under_excitation(forgetting, beta) -> None:
    ctrl, j_true, errors = _linear_broyden(forgetting, beta)
    assert errors[0] < 0.5
    assert errors[-1] < 1e-5 * errors[0]
    assert ctrl.state["updates"] >= 190  # a few random moves are under min_step_mm


def test_broyden_learns_the_camera_jacobian_from_rich_motion() -> None:
    """The real (nonlinear) camera, small random hand moves about a point: Ĵ -> J(W0).

    (A circle alone is not rich enough: its motion direction turns slowly, and a rank-one
    correction along it only rotates the error, see docs/baselines.md.)
    """
    p = _preset(**{"controller.kind": "broyden", "controller.broyden.update_gain": 1.0,
                   "controller.broyden.min_step_mm": 0.5})
    cam = Camera.from_params(p.camera)
    ctrl = LawRunner(p)
    w0 = cam.back_project((20.0, -30.0), 1500.0)
    j_true = cam.jacobian(w0)[:, [1, 2]]  # axis_map (y, z)
    rng = np.random.default_rng(5)

    def seen(w: np.ndarray) -> np.ndarray:
        return cam.project(w)

    w = w0.copy()
    m = seen(w)
    ctrl.reset(m[0], m[1], 0.0, 0.0, *w)
    for _ in range(300):
        w = w0.copy()
        w[1:] += rng.uniform(-3.0, 3.0, 2)  # moves of a few mm in random directions
        m = seen(w)
        ctrl.update(0.0, 0.0, m[0], m[1], *w)
    err = np.abs(_j(ctrl) - j_true).max()
    assert err < 0.01 * np.abs(j_true).max()


def test_ladrc_observer_tracks_a_constant_disturbance() -> None:
    """Plant dp/dt = b0 u + d: z2 -> d, z1 -> p and p -> p*."""
    b0, d, h, ref = 0.5, 20.0, 1e-3, 50.0
    axis = LadrcAxis(LadrcAxisGains(omega_o=40.0, omega_c=10.0, b0=b0))
    p = 0.0
    axis.reset(p)
    for _ in range(4000):
        u = axis.update(ref, p, h)
        p += h * (b0 * u + d)
    assert axis.z2 == pytest.approx(d, abs=1e-3)
    assert axis.z1 == pytest.approx(p, abs=1e-3)
    assert p == pytest.approx(ref, abs=1e-3)


def test_ladrc_observer_with_wrong_b0_estimates_the_total_disturbance() -> None:
    """With b ≠ b0 the ESO estimates the whole f = (b - b0) u + d, and the loop still settles."""
    b, b0, d, h, ref = 0.8, 0.5, -15.0, 1e-3, -30.0
    axis = LadrcAxis(LadrcAxisGains(omega_o=60.0, omega_c=8.0, b0=b0))
    p = 0.0
    axis.reset(p)
    for _ in range(6000):
        u = axis.update(ref, p, h)
        p += h * (b * u + d)
    assert axis.z2 == pytest.approx((b - b0) * u + d, abs=1e-3)
    assert p == pytest.approx(ref, abs=1e-3)


@pytest.mark.parametrize("name", ["ibvs-circle", "broyden-circle", "ladrc-circle"])
def test_baseline_presets_run_their_kind(name: str) -> None:
    p = load_builtin(name, overrides={"scenario.duration_s": 2.0})
    sim = Simulation(p)
    sim.run()
    assert sim.preset.controller.kind == name.split("-")[0]
    data = sim.trace().data
    assert np.isfinite(data).all()
    if name.startswith("ladrc"):  # z1 column is the reference it was given
        assert np.array_equal(data[:, INDEX["z1_x"]], data[:, INDEX["p_ref_x"]])
    else:  # z3 column is the feed-forward: a finite difference of the target samples
        r = data[:, INDEX["p_ref_x"]]
        v = data[:, INDEX["z3_x"]]
        assert np.allclose(v[1:], np.diff(r) / p.frame_dt_s, rtol=1e-12, atol=1e-9)
        assert v[0] == 0.0


def test_switching_kind_live_restarts_the_new_law_at_rest() -> None:
    p = load_builtin("paper-simulation")
    sim = Simulation(p)
    for _ in range(100):
        sim.step()
    sim.set_params(p.model_copy(update={"controller": p.controller.model_copy(
        update={"kind": "ladrc"})}))
    row = sim.step()
    assert sim.preset.controller.kind == "ladrc"
    # At rest on the measurement (z1 = y, z2 = 0, u = 0), one Euler step leaves z1 = y.
    assert row[INDEX["z2_x"]] == row[INDEX["pm_x"]]
    assert row[INDEX["z3_x"]] == 0.0
    assert math.isfinite(row[INDEX["u_x"]])
