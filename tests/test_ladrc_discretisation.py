"""The LADRC's two observers (controller.ladrc.discretisation): the exact one against pyadrc 0.6.1's
StateSpace, and the closed-loop poles of each against the equations."""

from __future__ import annotations

import math

import numpy as np
import pytest

from handeye_core.controllers import law_module
from handeye_core.laws.ladrc import LadrcAxisGains
from handeye_core.trace import INDEX
from tests.helpers import recorded_run

Axis = law_module("ladrc").Axis

pyadrc = pytest.importorskip("pyadrc")

#: Recorded noisy runs of the exact observer: the shipped 1 ms circle, and a 20 ms camera with
#: 3 substeps, a one-frame delay and a feed-forward-free law (omega_o h = 0.27 per substep).
ZOH_RUNS = [{"controller.ladrc.discretisation": "zoh", "scenario.duration_s": 6.0},
            {"controller.ladrc.discretisation": "zoh", "scenario.duration_s": 20.0,
             "camera.frame_period_s": 0.02, "controller.substeps": 3, "camera.delay_frames": 1,
             "controller.ladrc.y.omega_o": 25.0, "controller.ladrc.y.b0": 0.6}]


@pytest.mark.parametrize("over", ZOH_RUNS, ids=["1ms", "20ms-substeps-delay"])
def test_the_zoh_observer_and_law_equal_pyadrc(over) -> None:
    """Fed the measurements and targets of a recorded run, pyadrc's StateSpace (order 1, its
    gains from omega_c and omega_o) gives the run's observer states and commands to 1e-12.

    Ordering: pyadrc's ``__call__(y, u, r)`` updates its observer from the measurement y[k] and
    the *previous* command u[k-1] that its caller passes back, then takes u[k] from the updated
    estimate. handeye's zoh substep does the same in the same order, but keeps u[k-1] in its own
    state: so pyadrc is handed the command handeye gave one substep earlier (0 at the start, when
    both observers start at rest on the first measurement: eso_init = (y0, 0)). Each camera
    frame is ``substeps`` calls with the frame's (y, r) and delta = frame period / substeps.
    pyadrc computes its law as Kp/b0 r - w.xhat and its observer as matrix products, a
    different order of rounding than handeye's, hence a tolerance and not equality."""
    preset, rows = recorded_run("ladrc-circle", over)
    n = preset.controller.substeps
    h = preset.frame_dt_s / n
    for axis in ("x", "y"):
        g = getattr(preset.controller.ladrc, axis)
        y, r = rows[:, INDEX[f"pm_{axis}"]], rows[:, INDEX[f"p_ref_{axis}"]]
        ss = pyadrc.StateSpace(order=1, delta=h, b0=g.b0, w_cl=g.omega_c,
                               k_eso=g.omega_o / g.omega_c, eso_init=(y[0], 0.0))
        u, got_u, got_z = 0.0, np.zeros(len(rows)), np.zeros((len(rows), 2))
        for k in range(len(rows)):
            for _ in range(n):
                u = ss(float(y[k]), u, float(r[k]))
            got_u[k], got_z[k] = u, ss.eso_states.ravel()
        want_u = rows[:, INDEX[f"u_{axis}"]]
        want_z = rows[:, [INDEX[f"z2_{axis}"], INDEX[f"z3_{axis}"]]]  # LADRC's trace: z1, z2
        assert np.max(np.abs(want_u)) > 10.0  # the run did move
        np.testing.assert_allclose(got_u, want_u, rtol=0, atol=1e-12 * np.max(np.abs(want_u)))
        for j in range(2):
            scale = np.max(np.abs(want_z[:, j]))
            np.testing.assert_allclose(got_z[:, j], want_z[:, j], rtol=0, atol=1e-12 * scale)


def test_pyadrc_is_not_the_euler_observer() -> None:
    """The comparison above can fail: the default Euler observer of the same run differs from
    pyadrc by far more than the tolerance."""
    preset, rows = recorded_run("ladrc-circle", {"scenario.duration_s": 2.0})
    g, h = preset.controller.ladrc.x, preset.frame_dt_s
    ss = pyadrc.StateSpace(order=1, delta=h, b0=g.b0, w_cl=g.omega_c,
                           k_eso=g.omega_o / g.omega_c, eso_init=(rows[0, INDEX["pm_x"]], 0.0))
    u, got = 0.0, []
    for y, r in rows[:, [INDEX["pm_x"], INDEX["p_ref_x"]]]:
        u = ss(float(y), u, float(r))
        got.append(u)
    assert np.max(np.abs(np.array(got) - rows[:, INDEX["u_x"]])) > 1e-3


def closed_loop(gains: LadrcAxisGains, h: float, zoh: bool, j: float) -> np.ndarray:
    """The matrix of one axis's closed loop over one step, state (y, z1, z2, u): the compiled law
    (Axis) on each basis state gives the new (z1, z2, u), and the plant integrates that new u
    over the step, y+ = y + h j u+ (an integrator, exact under the zero-order hold), as the
    kernel's frame does. The law is linear, so its columns are its responses to unit states."""
    m = np.zeros((4, 4))
    for col in range(4):
        x = np.eye(4)[col]
        law = Axis(gains, zoh_h=h if zoh else None)
        law._c[:3] = x[1:]  # the observer state and the u it was fed
        u = law.update(0.0, x[0], h)  # reference 0: the autonomous loop
        m[:, col] = (x[0] + h * j * u, law.z1, law.z2, u)
    return m


@pytest.mark.parametrize("wo_h", [0.04, 0.5, 1.5, 3.0, 6.0])
@pytest.mark.parametrize("ratio", [4.0, 20.0])
def test_the_zoh_loops_poles_are_the_designed_ones(wo_h: float, ratio: float) -> None:
    """With the true plant gain (j = b0), the exact observer separates from the law: the loop's
    poles are the observer's double pole exp(-omega_o h), the law's 1 - omega_c h, and u's own
    pole at 0 (u is a function of the state, not a state), at any omega_o h."""
    h = 0.001
    g = LadrcAxisGains(omega_o=wo_h / h, omega_c=wo_h / h / ratio, b0=0.5)
    m = closed_loop(g, h, zoh=True, j=g.b0)
    beta = math.exp(-g.omega_o * h)
    want = np.poly([beta, beta, 1.0 - g.omega_c * h, 0.0])
    np.testing.assert_allclose(np.poly(m), want, rtol=0, atol=1e-12)
    assert np.max(np.abs(np.linalg.eigvals(m))) < 1.0


def test_the_euler_loop_has_the_poles_of_its_equations() -> None:
    """The Euler observer's loop from the compiled law equals the matrix written from its
    equations (laws/ladrc.py): z1+ = z1 + h (z2 + b0 u - l1 (z1 - y)), z2+ = z2 - h l2
    (z1 - y), u+ = (-omega_c z1+ - z2+) / b0, y+ = y + h j u+."""
    h, g, j = 0.001, LadrcAxisGains(omega_o=40.0, omega_c=10.0, b0=0.5), 0.5
    l1, l2, wc, b0 = 2 * g.omega_o, g.omega_o**2, g.omega_c, g.b0
    z1 = np.array([h * l1, 1 - h * l1, h, h * b0])  # over (y, z1, z2, u)
    z2 = np.array([h * l2, -h * l2, 1.0, 0.0])
    u = (-wc * z1 - z2) / b0
    want = np.vstack([np.eye(4)[0] + h * j * u, z1, z2, u])
    np.testing.assert_allclose(closed_loop(g, h, zoh=False, j=j), want, rtol=1e-12, atol=1e-12)
