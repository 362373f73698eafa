"""The dashboard's preparation of the compiled kernel (app/runtime/prepare.py) and the tracks
that step interpreted until it is loaded (app/runtime/track.py).

The compile itself is real only in test_browser_start.py (a fresh kernel cache); here the load is
a recorded stand-in, so what is checked is the bookkeeping: the start preset first, each other
kernel asked for once, a failure reported while the run goes on, and that every track asks for
its own kernel before it steps.
"""

from __future__ import annotations

from handeye_core.presets import load_builtin
from handeye_core.sweep import with_values

from app.runtime.prepare import Preparation, PrepState, kernel_key
from app.runtime.runner import Runner
from app.runtime.track import Track
from helpers import wait_for

START = load_builtin("paper-simulation")
IBVS = with_values(START, {"controller.kind": "ibvs"})
ARM = with_values(START, {"robot.kinematics": "arm"})


class Loads:
    """A stand-in for Preparation._load: records the presets, fails those asked to."""

    def __init__(self, fail: set[tuple[int, int]] = frozenset()):
        self.seen: list[tuple[int, int]] = []
        self.fail = fail

    def __call__(self, preset, compiling=lambda: None) -> None:
        key = kernel_key(preset)
        self.seen.append(key)
        if key in self.fail:
            raise RuntimeError("the compiling process ended with exit code 1")


def test_start_preset_first_then_each_other_kernel_once(monkeypatch):
    loads = Loads()
    prep = Preparation(START)
    monkeypatch.setattr(prep, "_load", loads)
    ran = []
    assert prep.when_ready(lambda: ran.append("ready")) is True  # deferred while preparing
    prep.start()
    assert prep.wait(10)
    assert prep.state().phase == "ready" and ran == ["ready"]
    for preset in (START, IBVS, IBVS, ARM, with_values(IBVS, {"controller.x.k0": 1.0})):
        prep.ensure(preset)  # the gains do not matter, only law and kinematics
    wait_for(lambda: len(loads.seen) == 3, 10, "the two kernels asked for")
    assert loads.seen == [kernel_key(START), kernel_key(IBVS), kernel_key(ARM)]
    assert kernel_key(IBVS) != kernel_key(START) != kernel_key(ARM)
    prep.stop()


def test_the_state_shown_is_the_first_kernels(monkeypatch):
    """The page's line and the ready line say whether the *first* kernel was compiled or loaded
    from the cache; a later kernel compiled in a child does not change that."""
    from app.runtime import prepare

    children = []
    monkeypatch.setattr(prepare, "is_cached", lambda p: kernel_key(p) == kernel_key(START))
    monkeypatch.setattr(prepare, "compile_in_child", lambda p, started: children.append(p))
    monkeypatch.setattr(prepare, "compile_for", lambda p: None)
    prep = Preparation(START)
    prep.start()
    assert prep.wait(10)
    prep.ensure(IBVS)
    wait_for(lambda: len(children) == 1, 10, "the later kernel's compile")
    assert prep.state().compiling is False
    prep.stop()


def test_a_failed_first_kernel_is_said_and_the_rest_still_prepared(monkeypatch):
    loads = Loads(fail={kernel_key(START)})
    prep = Preparation(START)
    monkeypatch.setattr(prep, "_load", loads)
    prep.start()
    assert prep.wait(10)
    state = prep.state()
    assert state.phase == "failed" and "exit code 1" in state.error
    assert "runs interpreted" in state.text()  # the run goes on without the compiled kernel
    prep.ensure(IBVS)
    wait_for(lambda: kernel_key(IBVS) in loads.seen, 10, "the kernel asked for")
    prep.stop()


def test_the_preparing_line_says_the_run_goes_on_meanwhile():
    text = PrepState("preparing", True, 2.0, 9.0).text()
    assert "first run only, about 9 s" in text and "7 s left" in text
    assert "runs interpreted meanwhile" in text and "same results" in text
    assert PrepState("ready", True, 9.0, 9.0).text() == ""


def test_a_track_asks_for_its_kernel_before_every_step_and_interprets():
    asked = []
    track = Track(START, 64, prepare=asked.append)
    assert track.sim._m.interpret is True
    track.advance(3)
    track.sim.set_params(IBVS)  # a law switched to live
    track.advance(2)
    assert [kernel_key(p) for p in asked] == [kernel_key(START), kernel_key(IBVS)]
    assert Track(START, 64).sim._m.interpret is False  # no preparation: compiles as before


def test_the_runner_gives_every_track_the_preparation():
    asked = []
    runner = Runner(START, prepare=asked.append)
    runner.set_compared(IBVS.controller, "ibvs")
    runner.step_once()
    runner.tick(0.0)
    assert {kernel_key(p) for p in asked} == {kernel_key(START), kernel_key(IBVS)}
    assert runner.compared is not None and runner.compared.sim._m.interpret is True


def test_the_rest_starts_once_only_after_the_first_kernel_and_only_with_rest(monkeypatch):
    started = []

    class Child:
        def __init__(self, target, args, *, name):
            self.name = name

        def start(self):
            started.append(self.name)
            return self

        def is_alive(self):
            return False

        def stop(self, ask=None, deadline_s=5.0):
            return 0

    from app.runtime import prepare

    monkeypatch.setattr(prepare, "ChildProcess", Child)
    prep = Preparation(START, rest=True)
    monkeypatch.setattr(prep, "_load", Loads())
    prep.start_rest()  # still preparing: nothing yet
    assert started == []
    prep.start()
    assert prep.wait(10)
    prep.start_rest()
    prep.start_rest()
    assert started == ["handeye-prepare-rest"]
    without = Preparation(START)  # rest not asked for (tests, tools)
    monkeypatch.setattr(without, "_load", Loads())
    without.start()
    assert without.wait(10)
    without.start_rest()
    assert started == ["handeye-prepare-rest"]
    prep.stop()
    without.stop()


def test_background_work_waits_for_the_kernel_and_the_first_tab(dash, monkeypatch):
    """The live map's worker and the other kernels' compile start once the first kernel is ready
    and the first tab has had FIRST_VIEW_S to come up, once."""
    import time

    from app.gui.dashboard import FIRST_VIEW_S

    calls = []
    monkeypatch.setattr(dash.robustness, "request", lambda: calls.append("map"))
    monkeypatch.setattr(dash.preparation, "start_rest", lambda: calls.append("rest"))
    phase = ["preparing"]
    monkeypatch.setattr(dash.preparation, "state",
                        lambda: PrepState(phase[0], True, 1.0, 9.0))
    now = time.monotonic()
    dash.started_at = now - 10.0
    dash.first_tab_at = now - 10.0
    assert dash.start_background() is False  # the first kernel is not ready
    phase[0] = "ready"
    dash.first_tab_at = now  # a tab that has just connected
    assert dash.start_background() is False and calls == []
    dash.first_tab_at = now - FIRST_VIEW_S - 0.1
    assert dash.start_background() is True
    assert dash.start_background() is True
    assert calls == ["map", "rest"]


def test_a_cached_first_kernel_waits_for_the_first_view_a_compile_does_not(monkeypatch):
    """With defer_cached (serve), loading a kernel numba's cache holds waits for view_up (the
    first view steps interpreted meanwhile); a kernel to compile is started at once, and
    without defer_cached nothing waits."""
    from app.runtime import prepare

    monkeypatch.setattr(prepare, "is_cached", lambda _preset: True)
    prep = Preparation(START, defer_cached=True)
    loads = Loads()
    monkeypatch.setattr(prep, "_load", loads)
    prep.start()
    assert not prep.wait(0.5) and loads.seen == [] and prep.state().phase == "preparing"
    assert prep.waits_for_view
    prep.view_up()
    assert prep.wait(10) and loads.seen == [kernel_key(START)] and not prep.waits_for_view
    prep.stop()
    for cached, defer in ((False, True), (True, False)):
        monkeypatch.setattr(prepare, "is_cached", lambda _preset, c=cached: c)
        other = Preparation(START, defer_cached=defer)
        monkeypatch.setattr(other, "_load", Loads())
        other.start()
        assert other.wait(10), (cached, defer)
        assert not other.waits_for_view  # nothing waits: a compile, or no deferral asked
        other.stop()


def test_a_waiting_first_load_ends_with_stop(monkeypatch):
    from app.runtime import prepare

    monkeypatch.setattr(prepare, "is_cached", lambda _preset: True)
    prep = Preparation(START, defer_cached=True)
    loads = Loads()
    monkeypatch.setattr(prep, "_load", loads)
    prep.start()
    prep.stop()
    prep._thread.join(5)
    assert not prep._thread.is_alive() and loads.seen == []


def test_the_dashboard_releases_the_first_load_after_the_first_view(server, tmp_path):
    """The render loop lets a cached first kernel load once the first tab has had FIRST_VIEW_S,
    or NO_TAB_LOAD_S after start without a tab."""
    import time

    from app.gui.dashboard import FIRST_VIEW_S, NO_TAB_LOAD_S, Dashboard

    server.gui.reset()
    server.scene.reset()
    d = Dashboard(server, START, "paper-simulation", tmp_path, defer_first_load=True)
    try:
        now = time.monotonic()
        d.started_at = now - NO_TAB_LOAD_S + 1.0
        assert d.release_first_load() is False and d.preparation.waits_for_view
        d.first_tab_at = now - FIRST_VIEW_S + 1.0  # a tab that connected a second ago
        assert d.release_first_load() is False and d.preparation.waits_for_view
        d.first_tab_at = now - FIRST_VIEW_S - 0.1
        assert d.release_first_load() is True and not d.preparation.waits_for_view
        d2 = Dashboard(server, START, "paper-simulation", tmp_path, defer_first_load=True)
        d2.started_at = now - NO_TAB_LOAD_S - 0.1  # no tab yet, long after start
        assert d2.release_first_load() is True and not d2.preparation.waits_for_view
        d2.stop()
    finally:
        d.stop()
