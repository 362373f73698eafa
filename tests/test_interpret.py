"""The kernel's interpreted twin (handeye_core/interpret.py) against the compiled kernel.

The reference is numba's compiled code, an independent engine for the same source: the twin must
give the same trace rows and leave the same state, metrics and delay line, bit for bit, for every
law, both kinematics and every scenario; a run switched from one engine to the other mid-way
must equal a run on one engine; and running the twin must compile nothing.
"""

from __future__ import annotations

import itertools
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from handeye_core import kernel as K
from handeye_core import members
from handeye_core.interpret import python_twin
from handeye_core.params import CONTROLLER_KINDS, SCENARIO_KINDS
from handeye_core.presets import load_builtin
from handeye_core.sim import Simulation
from handeye_core.sweep import with_values

REPO = Path(__file__).resolve().parent.parent


def _run(preset, interpreted: bool, chunks=(137,), switch_at: int | None = None,
         fallback: bool = False):
    """Every row of a run of ``preset`` and its arrays at the end; ``interpreted``: on the twin
    (up to frame ``switch_at``, then compiled, when given)."""
    sim = Simulation(preset, record=False, interpret=True)
    m = sim._m
    out = []
    for size in itertools.cycle(chunks):
        if sim.status != "running":
            break
        twin = interpreted and (switch_at is None or sim.frame < switch_at)
        if twin:
            m._entries.clear()
            real, K.loaded_one = K.loaded_one, lambda *a: None  # as before numba has it
            try:
                out.append(sim.advance(size))
            finally:
                K.loaded_one = real
            assert bool(m._entries) == fallback, "the compiled kernel stepped"
        else:
            m._entries.clear()
            out.append(sim.advance(size))
    return np.concatenate(out), [m.s.copy(), m.c.copy(), m.line.copy(), m.m.copy()]


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    """Equal bit for bit (a nan equals the same nan)."""
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


CASES = [(kind, scen, kin) for kind in CONTROLLER_KINDS for scen in SCENARIO_KINDS
         for kin in ("point", "arm")]


@pytest.mark.parametrize("kind,scen,kin", CASES)
def test_twin_equals_compiled_bit_for_bit(kind, scen, kin):
    preset = with_values(load_builtin("paper-simulation"), {
        "controller.kind": kind, "scenario.kind": scen, "robot.kinematics": kin,
        "camera.delay_frames": 2, "noise.sigma_px": 0.5, "scenario.duration_s": 0.6})
    rows_c, arrays_c = _run(preset, interpreted=False)
    rows_i, arrays_i = _run(preset, interpreted=True)
    assert len(rows_c) > 100
    assert _same(rows_i, rows_c)
    for got, want in zip(arrays_i, arrays_c):
        assert _same(got, want)


@pytest.mark.parametrize("kin", ["point", "arm"])
def test_twin_equals_compiled_under_disturbance_events(kin):
    """Every kind of event, each rule of events.py run interpreted and compiled."""
    from tests.test_events import SEQUENCE, _with

    preset = _with(SEQUENCE, **{"robot.kinematics": kin, "scenario.duration_s": 3.6,
                                "camera.delay_frames": 2})
    rows_c, arrays_c = _run(preset, interpreted=False)
    rows_i, arrays_i = _run(preset, interpreted=True)
    assert _same(rows_i, rows_c)
    for got, want in zip(arrays_i, arrays_c):
        assert _same(got, want)


@pytest.mark.parametrize("over", [
    {"scenario.duration_s": 0.15},
    {"scenario.duration_s": 0.06, "marker.blur_px": 0.8, "marker.sensor_noise_dn": 5.0,
     "marker.level": 20, "marker.background": 200},
    {"scenario.duration_s": 3.0, "camera.frame_period_s": 0.01, "controller.substeps": 10,
     "scenario.circle.radius_px": 400.0, "camera.max_lost_frames": 4, "marker.size_mm": 12.0},
], ids=["sharp", "blurred-noisy-dark", "lost"])
def test_twin_equals_compiled_in_image_mode(over):
    """raster.py's render and detector run interpreted and compiled: the same rows, lost
    column and state."""
    preset = with_values(load_builtin("paper-simulation"), {"camera.measure": "image", **over})
    rows_c, arrays_c = _run(preset, interpreted=False, chunks=(29,))
    rows_i, arrays_i = _run(preset, interpreted=True, chunks=(29,))
    assert rows_c.shape[1] == 19 and len(rows_c) > 20
    assert _same(rows_i, rows_c)
    for got, want in zip(arrays_i, arrays_c):
        assert _same(got, want)


@pytest.mark.parametrize("kind", CONTROLLER_KINDS)
@pytest.mark.parametrize("feed", [True, False])
def test_twin_equals_compiled_under_a_speed_limit(kind, feed):
    """The command limits and the anti-windup (or its absence) are the same code on both."""
    preset = with_values(load_builtin("paper-simulation"), {
        "controller.kind": kind, "robot.speed_limit_mm_s": 40.0, "robot.lag_tau_s": 0.02,
        "controller.feed_applied": feed, "controller.substeps": 3, "scenario.duration_s": 0.6})
    rows_c, arrays_c = _run(preset, interpreted=False)
    rows_i, arrays_i = _run(preset, interpreted=True)
    assert _same(rows_i, rows_c)
    for got, want in zip(arrays_i, arrays_c):
        assert _same(got, want)


@pytest.mark.parametrize("name", ["paper-simulation", "square-arm", "paper-experiment",
                                  "ibvs-circle"])
def test_builtin_presets_switched_mid_run(name):
    """Twin for the first frames, compiled after (the dashboard's first start), in odd chunks."""
    preset = with_values(load_builtin(name), {"scenario.duration_s": 1.5})
    rows_c, arrays_c = _run(preset, interpreted=False, chunks=(256,))
    rows_s, arrays_s = _run(preset, interpreted=True, chunks=(1, 7, 60), switch_at=100)
    assert _same(rows_s, rows_c)
    for got, want in zip(arrays_s, arrays_c):
        assert _same(got, want)


def test_a_divergence_is_the_same_on_both():
    """Gains that blow up: the stop rule fires at the same frame for the same reason."""
    preset = with_values(load_builtin("paper-simulation"), {
        "controller.x.k0": 5000.0, "controller.y.k0": 5000.0, "scenario.duration_s": 5.0})
    rows_c, arrays_c = _run(preset, interpreted=False)
    rows_i, arrays_i = _run(preset, interpreted=True)
    assert arrays_c[0][0, K.S_STATUS] == K.DIVERGED
    assert _same(rows_i, rows_c) and _same(arrays_i[0], arrays_c[0])


def test_python_raising_waits_for_the_compiled_kernel_and_compiles_nothing(monkeypatch):
    """Where Python raises (a float division by zero) and compiled code gives inf, the call is
    taken back and the run waits, compiling nothing on its thread; once the compiled kernel is
    loaded (elsewhere) it takes the call: the result is the compiled one."""
    preset = with_values(load_builtin("paper-simulation"), {"scenario.duration_s": 0.3})
    Simulation(preset, record=False).advance(1)  # the compiled kernel, loaded in this process
    want, want_arrays = _run(preset, interpreted=False)

    def scribbles_then_raises(pf, pi, cp, wp, s, c, line, m, *rest):
        s[:] = 7.0  # half-done work that must not survive
        m[:] = 7.0
        raise ZeroDivisionError("float division by zero")

    compiles = []
    real_entry = K.entry_one
    monkeypatch.setattr(members, "ADVANCE_ONE_PY", scribbles_then_raises)
    monkeypatch.setattr(K, "entry_one", lambda *a: compiles.append(a) or real_entry(*a))
    sim = Simulation(preset, record=False, interpret=True)
    fresh = [a.copy() for a in (sim._m.s, sim._m.c, sim._m.line, sim._m.m)]
    real_loaded, K.loaded_one = K.loaded_one, lambda *a: None  # as before numba has it
    try:
        for _ in range(3):  # each try waits: nothing stepped, nothing compiled, nothing drawn
            assert len(sim.advance(50)) == 0 and sim.waiting and sim.frame == 0
    finally:
        K.loaded_one = real_loaded
    assert compiles == []
    for a, b in zip((sim._m.s, sim._m.c, sim._m.line, sim._m.m), fresh):
        assert _same(a, b)
    got = [sim.advance(137) for _ in range(1000) if sim.status == "running"]  # now compiled
    assert sim.status != "running" and not sim.waiting and compiles == []
    assert _same(np.concatenate(got), want)
    for a, b in zip([sim._m.s, sim._m.c, sim._m.line, sim._m.m], want_arrays):
        assert _same(a, b)


def test_twin_is_the_kernels_code_rebound():
    """The twin runs the kernel's own code objects (one source), with its compiled callees
    swapped for twins (nothing of it is a numba dispatcher)."""
    twin = python_twin(K.advance_one)
    assert twin.__code__ is K.advance_one.py_func.__code__
    member = twin.__globals__["_member"]
    assert member.__code__ is K._member.py_func.__code__
    from handeye_core.jit import Dispatcher

    seen = [v for v in member.__globals__.values() if isinstance(v, Dispatcher)
            and v.py_func.__name__ in member.__code__.co_names]
    assert seen == []


def test_interpreting_compiles_nothing(tmp_path):
    """With an empty kernel cache, a Simulation told to interpret steps a whole short run
    without numba compiling anything, and its rows are the compiled kernel's."""
    code = """
import hashlib, json, sys
from numba.core import event
compiled = []
class Seen(event.Listener):
    def on_start(self, e): compiled.append(str(e.data.get("dispatcher")))
    def on_end(self, e): pass
event.register("numba:compile", Seen())
from handeye_core.presets import load_builtin
from handeye_core.sim import Simulation
from handeye_core.sweep import with_values
p = with_values(load_builtin("paper-simulation"), {"scenario.duration_s": 0.5})
sim = Simulation(p, interpret=True)
sim.run()
print(json.dumps({"compiled": compiled, "rows": sim.rows.tobytes().hex()}))
"""
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba"))
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, env=env, capture_output=True,
                         text=True, timeout=120, check=True)
    got = json.loads(out.stdout.strip().splitlines()[-1])
    assert got["compiled"] == []
    want = Simulation(with_values(load_builtin("paper-simulation"),
                                  {"scenario.duration_s": 0.5})).run().trace.data
    assert bytes.fromhex(got["rows"]) == want.tobytes()
