"""The runner's thread ownership: what the view reads is only written under the lock it reads
under, and concurrent commands and views against a running simulation thread never fail."""

from __future__ import annotations

import threading

from app.runtime.playback import Pace
from app.runtime.runner import Runner
from handeye_core.presets import load_builtin


class _GuardedPace(Pace):
    """A Pace that fails the moment it is changed without the runner's state lock held."""

    def __init__(self, lock: threading.Lock) -> None:
        super().__init__()
        self.lock, self.unguarded = lock, []

    def _check(self, what: str) -> None:
        if not self.lock.locked():
            self.unguarded.append(what)

    def mark(self, wall: float, sim_t: float, playing: bool) -> None:
        self._check("mark")
        super().mark(wall, sim_t, playing)

    def clear(self) -> None:
        self._check("clear")
        super().clear()


def test_rate_marks_change_only_under_the_state_lock() -> None:
    r = Runner(load_builtin("paper-simulation"))
    r._pace = pace = _GuardedPace(r._state)
    r.play()
    for _ in range(5):
        r.tick(0.05)
    r.reset()
    r.pause()
    r.tick(0.05)
    r.play()
    r.tick(0.05)
    assert pace.unguarded == []


def test_views_and_commands_from_many_threads_while_the_thread_steps() -> None:
    r = Runner(load_builtin("paper-simulation"), tick_s=0.001)
    r.set_speed(20.0)
    errors: list[BaseException] = []
    views: list[int] = []
    stop = threading.Event()

    def reader() -> None:
        try:
            while not stop.is_set():
                v = r.view(window_s=2.0, max_rows=200)
                assert v.error == "", v.error
                views.append(v.frame)
        except BaseException as exc:  # reported below, with the thread's traceback lost
            errors.append(exc)

    def commander() -> None:
        try:
            for i in range(400):
                (r.play if i % 3 else r.pause)()
                if i % 50 == 0:
                    r.reset()
                r.set_speed(1.0 + i % 7)
                _ = (r.playing, r.speed)
        except BaseException as exc:
            errors.append(exc)

    r.start()
    threads = [threading.Thread(target=reader) for _ in range(2)]
    threads.append(threading.Thread(target=commander))
    for t in threads:
        t.start()
    threads[-1].join(30)
    r.play()
    # Wait until the run has stepped while readers read (no fixed sleep).
    deadline = threading.Event()
    for _ in range(3000):
        if r.view().frame > 50 and len(views) > 20:
            break
        deadline.wait(0.01)
    stop.set()
    for t in threads:
        t.join(30)
    r.stop()
    assert errors == []
    assert len(views) > 20 and r.view().error == ""
    assert not any(e.kind == "error" for e in r.pop_events())
