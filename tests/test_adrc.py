"""fal (eq. 13) and the per-axis ADRC (eq. 12) against properties of the equations."""

from __future__ import annotations

import math

import numpy as np
import pytest

from handeye_core.controllers import law_module
from handeye_core.laws.adrc import AxisGains

AdrcAxis = law_module("adrc").Axis
fal = law_module("adrc").fal


@pytest.mark.parametrize("alpha,delta", [(0.5, 0.1), (0.1, 8.0), (0.9, 10.0), (1.0, 2.0)])
def test_fal_matches_eq13_and_is_continuous_and_odd(alpha, delta):
    for e in np.linspace(-30, 30, 241):
        expected = abs(e) ** alpha * math.copysign(1, e) if abs(e) > delta else e / delta ** (1 - alpha)
        assert fal(e, alpha, delta) == pytest.approx(expected, rel=1e-12, abs=1e-15)
        assert fal(-e, alpha, delta) == pytest.approx(-fal(e, alpha, delta), rel=1e-12, abs=1e-15)
    # Continuous at the edge of the linear zone: delta / delta^(1-a) = delta^a.
    for edge in (delta * (1 - 1e-9), delta * (1 + 1e-9)):
        assert fal(edge, alpha, delta) == pytest.approx(delta**alpha, rel=1e-6)
    assert fal(0.0, alpha, delta) == 0.0


def test_fal_alpha_one_is_linear():
    for e in (-5.0, -0.01, 0.0, 0.3, 7.0):
        assert fal(e, 1.0, 0.5) == pytest.approx(e)


def _inline_matches_fal(gains: AxisGains) -> None:
    """The inlined hot loop of AdrcAxis.update equals eq. 12 written with fal()."""
    ctrl = AdrcAxis(gains)
    ctrl.reset(3.0)
    z1, z2, z3, u = 3.0, 3.0, 0.0, 0.0
    g, h = gains, 0.001
    rng = np.random.default_rng(1)
    for _ in range(500):
        ref, y = rng.uniform(-200, 200), rng.uniform(-200, 200)
        ctrl.update(ref, y, h)
        e0 = z2 - y
        dz1 = -g.r * fal(z1 - ref, g.alpha0, g.delta0)
        dz2 = z3 - g.b1 * fal(e0, g.alpha1, g.delta1) + g.j_hat * u
        dz3 = -g.b2 * fal(e0, g.alpha2, g.delta2)
        z1, z2, z3 = z1 + h * dz1, z2 + h * dz2, z3 + h * dz3
        u = g.k0 * fal(z1 - z2, g.alpha, g.delta) - z3 / g.j_hat
        assert (ctrl.z1, ctrl.z2, ctrl.z3, ctrl.u) == pytest.approx((z1, z2, z3, u), rel=1e-12,
                                                                    abs=1e-9)


def test_update_is_eq12_with_euler():
    _inline_matches_fal(AxisGains())
    _inline_matches_fal(AxisGains(r=130, delta0=15, b1=80, delta1=8, b2=100, delta2=8, k0=400,
                                  alpha=0.1, j_hat=0.4))


def test_td_reaches_a_step_in_the_time_of_its_ode():
    # dz/dt = -r sqrt(|z|) from z = e0 reaches 0 at T = 2 sqrt(e0) / r (alpha0 = 0.5).
    r, e0, h = 30.0, 150.0, 1e-4
    ctrl = AdrcAxis(AxisGains(r=r, alpha0=0.5, delta0=0.01))
    ctrl.reset(0.0)
    t, target = 0.0, e0
    t_theory = 2 * math.sqrt(e0) / r
    while abs(ctrl.z1 - target) > 0.05 and t < 5:
        ctrl.update(target, 0.0, h)
        t += h
    assert t == pytest.approx(t_theory, rel=0.03)
    for _ in range(20000):  # and stays there
        ctrl.update(target, 0.0, h)
    assert ctrl.z1 == pytest.approx(target, abs=0.05)


def test_eso_z3_converges_to_a_constant_injected_disturbance():
    # Plant of eq. 10: dp/dt = a + J_hat u with a constant a; the ESO's z3 must estimate a, and
    # the loop must hold p at a still target despite it.
    gains = AxisGains(r=30, b1=80, alpha1=0.5, delta1=1, b2=400, alpha2=0.5, delta2=1, k0=20,
                      alpha=1.0, delta=1, j_hat=0.5)
    ctrl = AdrcAxis(gains)
    a, h, p = 40.0, 1e-3, 0.0
    ctrl.reset(p)
    for _ in range(20000):
        u = ctrl.update(10.0, p, h)
        p += h * (a + gains.j_hat * u)
    assert ctrl.z3 == pytest.approx(a, rel=0.02)
    assert p == pytest.approx(10.0, abs=0.1)


def test_set_gains_keeps_state():
    ctrl = AdrcAxis(AxisGains())
    ctrl.reset(5.0)
    for _ in range(100):
        ctrl.update(50.0, 5.0, 0.001)
    before = (ctrl.z1, ctrl.z2, ctrl.z3, ctrl.u)
    ctrl.set_gains(AxisGains(k0=200.0))
    assert (ctrl.z1, ctrl.z2, ctrl.z3, ctrl.u) == before
    assert ctrl.gains.k0 == 200.0
