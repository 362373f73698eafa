"""Child processes have one stop protocol (app/runtime/processes.ChildProcess: ask, wait up to a
deadline, kill), the live map starts one worker however many threads submit at once and keeps
bounded bookkeeping, and the preparation keeps only its running children."""

from __future__ import annotations

import multiprocessing
import signal
import threading
import time

import numpy as np

from app.runtime.prepare import Preparation
from app.runtime.processes import SPAWN, ChildProcess
from app.runtime.robust_map import KEEP_IDS, LiveMap, MapResult
from handeye_core import presets as store
from helpers import wait_for

START = store.load_builtin("paper-simulation")


def ignores_every_stop(ready) -> None:  # noqa: ANN001
    """A child stuck as in a device call: SIGTERM ignored, never reads its stop request."""
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    ready.set()
    while True:
        time.sleep(1.0)


def stops_when_asked(stop) -> None:  # noqa: ANN001
    stop.wait(60.0)


def ends_at_once() -> None:
    return None


def echo_map(req, stop=None) -> MapResult:  # noqa: ANN001
    """A live map's worker computing nothing: an empty map of the request (fast)."""
    empty = np.zeros((len(req.pitch), len(req.yaw)))
    return MapResult(req.id, req.yaw, req.pitch, empty, empty.astype(int), {}, 0.0)


def test_a_child_that_ignores_the_stop_is_killed_within_the_deadline():
    ready = SPAWN.Event()
    child = ChildProcess(ignores_every_stop, (ready,), name="handeye-test-stuck").start()
    assert ready.wait(60.0), "the child did not start"
    asked = []
    t0 = time.monotonic()
    code = child.stop(lambda: (asked.append(True), child._process.terminate()), deadline_s=0.5)
    took = time.monotonic() - t0
    assert asked == [True]
    assert code == -signal.SIGKILL and not child.is_alive()
    assert 0.5 <= took < 0.5 + 2.5, took  # the deadline, then the kill and the reaping


def test_a_child_that_obeys_ends_by_itself_and_is_not_killed():
    stop = SPAWN.Event()
    child = ChildProcess(stops_when_asked, (stop,), name="handeye-test-obeys").start()
    wait_for(child.is_alive, timeout_s=60, what="the child")
    assert child.stop(stop.set, deadline_s=30.0) == 0


def test_stopping_a_child_never_started_or_ended_does_nothing():
    child = ChildProcess(ends_at_once, name="handeye-test-idle")
    assert child.stop(lambda: (_ for _ in ()).throw(AssertionError("asked"))) is None
    child.start()
    assert child.join(60.0) == 0
    assert child.stop(lambda: (_ for _ in ()).throw(AssertionError("asked"))) == 0


def _map_workers(name: str) -> list:
    return [p for p in multiprocessing.active_children() if p.name == name]


def test_two_first_submits_from_two_threads_start_one_worker():
    name = "handeye-test-map"
    live = LiveMap(lambda _r: None, lambda _e: None, compute=echo_map, name=name)
    barrier = threading.Barrier(2)
    ids: list[int] = []

    def submit(duration_s: float) -> None:
        barrier.wait()
        ids.append(live.submit(START, (0.0,), (0.0,), duration_s))

    threads = [threading.Thread(target=submit, args=(d,)) for d in (1.0, 2.0)]
    try:
        for th in threads:
            th.start()
        for th in threads:
            th.join(60.0)
        assert sorted(ids) == [0, 1]
        assert len(_map_workers(name)) == 1
        wait_for(lambda: live.shown_id == 1 or live.counts.done >= 1, timeout_s=120,
                 what="a map of the worker")
        assert len(_map_workers(name)) == 1
    finally:
        live.close()
    assert _map_workers(name) == []


def test_the_live_maps_bookkeeping_is_bounded():
    shown: list[MapResult] = []
    live = LiveMap(shown.append, lambda _e: None, debounce_s=0.0, compute=echo_map,
                   name="handeye-test-bounded")
    try:
        last = -1
        for i in range(3 * KEEP_IDS):
            last = live.submit(START, (0.0,), (0.0,), 1.0 + i)
            if i % 40 == 0:  # a few are computed and shown along the way
                wait_for(lambda rid=last: live.shown_id == rid, timeout_s=120, what="a map")
        wait_for(lambda: live.shown_id == last, timeout_s=120, what="the last map")
        assert len(live._submitted) <= KEEP_IDS
        assert live.counts.shown_ids[-1] == last and len(live.counts.shown_ids) <= KEEP_IDS
        assert shown[-1].id == last and shown[-1].submitted_at > 0.0  # its own submit time
    finally:
        live.close()


def test_the_preparation_keeps_only_its_running_children_and_stops_them():
    prep = Preparation(START)
    stop = SPAWN.Event()
    ended = ChildProcess(ends_at_once, name="handeye-test-ended").start()
    assert ended.join(60.0) == 0
    running = ChildProcess(stops_when_asked, (stop,), name="handeye-test-running").start()
    threads = [threading.Thread(target=prep._adopt, args=(c,)) for c in (ended, running)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    prep._adopt(ChildProcess(ends_at_once, name="handeye-test-ended-2").start())
    assert ended not in prep._children and running in prep._children
    prep.stop()  # SIGTERM: the running one ends (killed if it did not within the deadline)
    assert not running.is_alive() and prep._children == []
    late = ChildProcess(stops_when_asked, (SPAWN.Event(),), name="handeye-test-late").start()
    prep._adopt(late)  # adopted after stop: stopped at once
    assert not late.is_alive()


def compiles_a_new_function(report, should_stop) -> int:  # noqa: ANN001
    """(in a job's worker) Compile a function numba has never seen; how many compiles started."""
    from numba.core import event

    from handeye_core.jit import njit

    started = []

    class Seen(event.Listener):
        def on_start(self, e):  # noqa: ANN001
            started.append(e)

        def on_end(self, e):  # noqa: ANN001
            pass

    event.register("numba:compile", Seen())
    njit(cache=False)(lambda x: x * 3.0 + 1.0)(2.0)
    return len(started)


def test_a_background_job_compiling_says_nothing_on_the_terminal(capfd):
    """The dashboard's terminal says "ready" once; a job's worker (live views, tune, sweep) that
    compiles afterwards does not print numba's "compiling the simulation kernel" notice."""
    from app.runtime.processes import run_in_process

    capfd.readouterr()
    n = run_in_process(compiles_a_new_function, (), on_progress=lambda _p: None,
                       stop_requested=lambda: False)
    assert n >= 1  # it did compile
    assert "compiling" not in capfd.readouterr().err
