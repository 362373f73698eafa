"""The dashboard's simulation thread never compiles: a track whose interpreted twin cannot go on
waits for its compiled kernel, which is compiled and loaded in another thread (the preparation's),
and the tracks stay in lockstep meanwhile; the rows are the compiled kernel's."""

from __future__ import annotations

import threading
import time

from numba.core import event as numba_event

from handeye_core import kernel as K
from handeye_core import members
from handeye_core.controllers import controller_for
from handeye_core.presets import load_builtin
from handeye_core.sim import Simulation
from handeye_core.sweep import with_values

from app.runtime.prepare import compile_for
from app.runtime.runner import Runner
from app.runtime.track import compared_preset
from helpers import wait_for

START = with_values(load_builtin("paper-simulation"), {"scenario.duration_s": 2.0})
IBVS = with_values(START, {"controller.kind": "ibvs"})


class Compiles(numba_event.Listener):
    """The threads numba compiles on (numba:compile is a compile, not a load from its cache)."""

    def __init__(self) -> None:
        self.threads: list[str] = []

    def on_start(self, event) -> None:  # noqa: ANN001
        self.threads.append(threading.current_thread().name)

    def on_end(self, event) -> None:  # noqa: ANN001
        pass


def test_a_waiting_track_is_caught_up_with_a_kernel_loaded_elsewhere(monkeypatch):
    ibvs = controller_for("ibvs").law_id
    loaded = threading.Event()  # the preparation has loaded ibvs's kernel in this process
    real_loaded, real_twin, real_entry = K.loaded_one, members.ADVANCE_ONE_PY, K.entry_one
    entries: list[str] = []  # threads asking numba for a kernel (compiled or loaded)

    def loaded_one(law, kin, image, args):  # noqa: ANN001
        return real_loaded(law, kin, image, args) if law != ibvs or loaded.is_set() else None

    def twin(*args):  # ibvs's interpreted twin cannot go on (as Python raising at a division)
        if args[-3] == ibvs:
            raise ZeroDivisionError("float division by zero")
        return real_twin(*args)

    def entry_one(*args):  # noqa: ANN002
        entries.append(threading.current_thread().name)
        return real_entry(*args)

    monkeypatch.setattr(K, "loaded_one", loaded_one)
    monkeypatch.setattr(K, "entry_one", entry_one)
    monkeypatch.setattr(members, "ADVANCE_ONE_PY", twin)

    asked: list[str] = []

    def prepare(preset) -> None:  # noqa: ANN001  (Preparation.ensure's part: load in a thread)
        if preset.controller.kind == "ibvs" and not asked:
            asked.append("ibvs")
            threading.Thread(target=lambda: (release.wait(120), compile_for(preset),
                                             loaded.set()), name="prep").start()

    release = threading.Event()
    compiles = Compiles()
    runner = Runner(START, prepare=prepare, tick_s=0.005)
    runner.set_compared(IBVS.controller, "ibvs")
    with numba_event.install_listener("numba:compile", compiles):
        runner.start()
        try:
            runner.play()
            wait_for(lambda: runner.live.sim.frame > 0, timeout_s=60, what="the live run")
            wait_for(lambda: runner.compared is not None and runner.compared.sim.waiting,
                     timeout_s=60, what="the compared run waiting")
            frame = runner.live.sim.frame
            time.sleep(0.5)  # the compared run waits, and so does the live run
            assert runner.compared.sim.waiting and runner.live.sim.frame == frame
            assert runner.compared.sim.frame < frame
            release.set()
            wait_for(lambda: runner.live.sim.status != "running", timeout_s=120,
                     what="the end of the run")
        finally:
            runner.stop()
    assert "handeye-sim" not in entries + compiles.threads and "MainThread" not in entries
    assert "prep" in entries  # the hook sees the kernel's compile or load
    live, compared = runner.live.sim, runner.compared.sim
    assert compared.frame == live.frame  # in lockstep again
    want = Simulation(compared_preset(START, IBVS.controller), record=False)
    want.advance(compared.frame)
    for got, ref in zip((compared._m.s, compared._m.c, compared._m.line, compared._m.m),
                        (want._m.s, want._m.c, want._m.line, want._m.m)):
        assert got.tobytes() == ref.tobytes()


def test_a_kernel_that_never_comes_is_an_error_not_a_frozen_run(monkeypatch):
    """The preparation failed (or never loads the kernel a waiting track needs): after
    WAIT_LIMIT_S the run stops with the reason, and Reset goes through again."""
    from app.runtime import runner as R

    ibvs = controller_for("ibvs").law_id
    real_loaded, real_twin = K.loaded_one, members.ADVANCE_ONE_PY

    def twin(*args):  # ibvs's interpreted twin cannot go on, and no kernel ever comes
        if args[-3] == ibvs:
            raise ZeroDivisionError("float division by zero")
        return real_twin(*args)

    monkeypatch.setattr(K, "loaded_one",
                        lambda law, *a: None if law == ibvs else real_loaded(law, *a))
    monkeypatch.setattr(members, "ADVANCE_ONE_PY", twin)
    monkeypatch.setattr(R, "WAIT_LIMIT_S", 0.5)
    runner = Runner(START, prepare=lambda preset: None, tick_s=0.005)
    runner.set_compared(IBVS.controller, "ibvs")
    runner.start()
    try:
        runner.play()
        wait_for(lambda: runner.view().error != "", timeout_s=60, what="the error")
        view = runner.view()
        assert "has not come in 0.5 s" in view.error and not view.playing
        assert any(e.kind == "error" and "compiled simulation" in e.message
                   for e in runner.pop_events())
        runner.set_compared(None)  # commands go through again
        runner.reset()
        runner.play()
        frame = runner.live.sim.frame
        wait_for(lambda: runner.live.sim.frame > frame + 10, timeout_s=60, what="the live run")
        assert runner.view().error == ""
    finally:
        runner.stop()


def test_a_failed_preparation_stops_the_waiting_run_at_once_with_why(monkeypatch):
    """The preparation tells the runner when a kernel could not be prepared: a track that waits
    for it stops at its next tick with the preparation's reason, long before the wait limit."""
    from app.runtime import prepare as P
    from app.runtime import runner as R

    ibvs = controller_for("ibvs").law_id
    real_loaded, real_twin, real_compile = K.loaded_one, members.ADVANCE_ONE_PY, P.compile_for

    def twin(*args):  # ibvs's interpreted twin cannot go on
        if args[-3] == ibvs:
            raise ZeroDivisionError("float division by zero")
        return real_twin(*args)

    def compile_for(preset):  # noqa: ANN001
        if preset.controller.kind == "ibvs":
            raise RuntimeError("no compiler for ibvs here")
        real_compile(preset)

    monkeypatch.setattr(K, "loaded_one",
                        lambda law, *a: None if law == ibvs else real_loaded(law, *a))
    monkeypatch.setattr(members, "ADVANCE_ONE_PY", twin)
    monkeypatch.setattr(P, "is_cached", lambda preset: True)  # loaded here, no child
    monkeypatch.setattr(P, "compile_for", compile_for)
    prep = P.Preparation(START)
    runner = Runner(START, prepare=prep.ensure, tick_s=0.005)
    prep.on_failure(runner.preparation_failed)
    runner.set_compared(IBVS.controller, "ibvs")
    prep.start()
    runner.start()
    try:
        runner.play()
        t0 = time.monotonic()
        wait_for(lambda: runner.view().error != "", timeout_s=60, what="the error")
        took = time.monotonic() - t0
        view = runner.view()
        assert "preparing it failed" in view.error and "no compiler for ibvs here" in view.error
        assert not view.playing and took < R.WAIT_LIMIT_S / 6, took
        assert prep.state().phase == "ready"  # the first kernel (the live run's) was prepared
    finally:
        runner.stop()
        prep.stop()


#: A fresh process (nothing of numba's loaded yet): the dashboard's wiring of a Runner and its
#: Preparation, a kinematic arm switched to MuJoCo's dynamic arm mid-run (the same kernel as the
#: kinematic arm: only the MuJoCo loop's pieces are new), then Reset. It prints every numba
#: function first called (compiled, or loaded from numba's cache) and the thread it was on.
MUJOCO_SCRIPT = r"""
import json, sys, threading
from numba.core import dispatcher as D

first = []
real = D.Dispatcher.compile

def compile(self, sig):
    first.append((threading.current_thread().name, self.py_func.__name__))
    return real(self, sig)

D.Dispatcher.compile = compile

from handeye_core.params import Preset
from app.runtime.prepare import Preparation
from app.runtime.runner import Runner
from helpers import wait_for

if __name__ == "__main__":
    d = {"camera": {"frame_period_s": 0.02}, "scenario": {"duration_s": 4.0}}
    arm = Preset.model_validate({**d, "robot": {"kinematics": "arm"}})
    dynamic = Preset.model_validate({**d, "robot": {"kinematics": "mujoco"}})
    prep = Preparation(arm)
    runner = Runner(arm, prepare=prep.ensure, tick_s=0.005)
    prep.start()
    runner.start()
    try:
        runner.play()
        wait_for(lambda: runner.live.sim.frame > 5, timeout_s=300, what="the kinematic arm")
        runner.publish(dynamic)
        at = runner.live.sim.frame
        wait_for(lambda: runner.live.sim.frame > at + 20, timeout_s=300, what="MuJoCo's arm")
        mujoco_frames = runner.live.sim.frame - at
    finally:
        runner.stop()
        prep.stop()
    print(json.dumps({"first": first, "mujoco_frames": mujoco_frames}))
"""


def test_a_switch_to_mujocos_arm_compiles_nothing_on_the_simulation_thread(tmp_path):
    """MuJoCo's loop steps from Python through compiled pieces (mujoco_loop.py) that the kernel's
    preparation did not load: the preparation loads them (a MuJoCo key of its own), the track
    waits for them meanwhile, and the simulation thread first calls none of them."""
    import json
    import os
    import subprocess
    import sys
    from pathlib import Path

    import pytest

    pytest.importorskip("mujoco", reason="MuJoCo is not installed (the mujoco extra)")
    from handeye_core import mujoco_loop

    root = Path(__file__).resolve().parent.parent
    script = tmp_path / "mujoco_switch.py"
    script.write_text(MUJOCO_SCRIPT)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(root), str(root / "tests")])}
    proc = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                          timeout=600, env=env, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    on_sim = [name for thread, name in out["first"] if thread == "handeye-sim"]
    assert on_sim == [], on_sim
    prepared = {name for thread, name in out["first"] if thread == "handeye-prepare"}
    loop_pieces = {f.py_func.__name__ for f in mujoco_loop.pieces(True, False)}
    assert loop_pieces <= prepared  # loaded here for the first time: not a vacuous pass
    assert out["mujoco_frames"] > 20
