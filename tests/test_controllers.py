"""The law registry and the kernel's dispatch built from it (controllers/__init__.py)."""

from __future__ import annotations

import numpy as np
import pytest
from numba import njit

from handeye_core.command import unlimited
from handeye_core.controllers import (_LAWS, CONTROLLERS, N_PARAMS, N_STATE, Law, LawRunner,
                                      dispatch_reset, dispatch_update)
from handeye_core.presets import load_builtin
from handeye_core.sim import Simulation
from handeye_core.trace import INDEX


@pytest.mark.parametrize("law", _LAWS, ids=[law.kind for law in _LAWS])
def test_the_kernel_runs_every_registered_law(law: Law) -> None:
    """A closed-loop run of each registered kind gives, frame by frame, the commands and trace
    columns of that law stepped on its own (LawRunner) on the same measurements, target and hand
    position: the kernel's dispatch reaches every law of the registry, and only that one."""
    p = load_builtin("paper-simulation", overrides={"controller.kind": law.kind,
                                                     "scenario.duration_s": 0.3})
    rows = Simulation(p).run().trace.data
    assert len(rows) == 300
    ctrl = LawRunner(p)
    col = [INDEX[k] for k in ("pm_x", "pm_y", "p_ref_x", "p_ref_y", "w_x", "w_y", "w_z")]
    mx, my, rx, ry, wx, wy, wz = rows[0, col]
    ctrl.reset(mx, my, rx, ry, wx, wy, wz)
    for row in rows:
        mx, my, rx, ry, wx, wy, wz = row[col]
        ux, uy = ctrl.update(rx, ry, mx, my, wx, wy, wz)
        assert (ux, uy) == (row[INDEX["u_x"]], row[INDEX["u_y"]])
        assert ctrl.z.tolist() == row[INDEX["z1_x"]:].tolist()


@njit
def _marker_reset(c, p, mx, my, rx, ry, wx, wy, wz, ix, iy):
    c[0] = -7.0


@njit
def _marker_update(c, p, cam, rx, ry, mx, my, wx, wy, wz, ix, iy, fdt, h, n, z, lim):
    c[0] += 1.0
    z[0] = p[0]
    return mx + 2.0 * rx, my - ry


def test_a_law_added_to_the_registry_is_dispatched() -> None:
    """The dispatch is derived from the registry: a new law (here a marker whose command cannot
    come from another law) in the tuple is reached by its id, and the others keep theirs."""
    marker = Law("marker", 1, "controller", object, lambda preset: [], ("n",),
                        ("a", "b", "c", "d", "e", "f"), _marker_reset, _marker_update)
    adrc = CONTROLLERS["adrc"]
    laws = (adrc, marker)
    reset, update = dispatch_reset(laws), dispatch_update(laws)
    cam, z = np.zeros(14), np.zeros(6)
    p = np.zeros(N_PARAMS)
    p[0] = 3.5
    c = np.zeros(N_STATE)
    reset(1, c, p, 1.0, 2.0, 3.0, 4.0, 0.0, 0.0, 0.0, 1, 2)
    assert c[0] == -7.0
    lim = unlimited()
    assert update(1, c, p, cam, 10.0, 20.0, 1.0, 2.0, 0.0, 0.0, 0.0, 1, 2, 1e-3, 1e-3, 1,
                  z, lim) == (21.0, -18.0)
    assert c[0] == -6.0 and z[0] == 3.5
    # id 0 is still ADRC: the same result as its own compiled update on a copy of the state
    p = np.zeros(N_PARAMS)
    p[:34] = adrc.pack(load_builtin("paper-simulation"))
    c = np.zeros(N_STATE)
    reset(0, c, p, 1.0, 2.0, 3.0, 4.0, 0.0, 0.0, 0.0, 1, 2)
    own = c.copy()
    args = (p, cam, 10.0, 20.0, 1.0, 2.0, 0.0, 0.0, 0.0, 1, 2, 1e-3, 1e-3, 1)
    assert update(0, c, *args, np.zeros(6), lim) == adrc.update(own, *args, np.zeros(6), lim)
    assert c.tolist() == own.tolist() and own[0] != -6.0
