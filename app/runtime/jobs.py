"""Background jobs of the dashboard (a sweep, a tuning run): one thread per job, one job per kind.

A GUI callback only calls :meth:`Job.start`, which returns at once; the work runs in its own daemon
thread, never in viser's callback pool or its event loop. The work function receives the job and
polls :attr:`Job.stop_requested` (the Stop button sets it) through its progress callback. A job
of a kind that is already running is refused. An exception in the work is logged and handed to
``on_error`` (the panel shows it to the user), never swallowed.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from typing import Any

from app.runtime.processes import error_line

log = logging.getLogger(__name__)


class Job:
    """One kind of background work (e.g. "sweep"): at most one running at a time."""

    def __init__(self, name: str, on_done: Callable[[Any], None],
                 on_error: Callable[[str], None]):
        self.name = name
        self._on_done, self._on_error = on_done, on_error
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self.result: Any = None
        self.error = ""

    @property
    def running(self) -> bool:
        t = self._thread
        return t is not None and t.is_alive()

    @property
    def stop_requested(self) -> bool:
        return self._stop.is_set()

    def start(self, work: Callable[[Job], Any], on_start: Callable[[], None] | None = None) -> bool:
        """Run ``work(job)`` in a new thread; False (nothing started) if this job already runs.

        ``on_start`` runs just before the thread starts (the panel shows the run), so the report
        of a job that fails at once always comes after it.
        """
        with self._lock:
            if self.running:
                return False
            self._stop.clear()
            self.result, self.error = None, ""
            if on_start is not None:
                on_start()
            self._thread = threading.Thread(target=self._run, args=(work,),
                                            name=f"handeye-{self.name}", daemon=True)
            self._thread.start()
            return True

    def stop(self) -> None:
        """Ask the work to stop at its next progress report (it keeps what it has)."""
        self._stop.set()

    def wait(self, timeout: float | None = None) -> bool:
        """Wait for the job's thread; True when it has ended."""
        t = self._thread
        if t is not None:
            t.join(timeout)
        return not self.running

    def _run(self, work: Callable[[Job], Any]) -> None:
        try:
            result = work(self)
        except Exception as exc:  # shown to the user by on_error: never a silent freeze
            log.exception("%s job failed", self.name)
            self.error = error_line(exc)
            try:
                self._on_error(self.error)
            except Exception:
                log.exception("%s job: reporting the error failed", self.name)
            return
        self.result = result
        try:
            self._on_done(result)
        except Exception as exc:
            log.exception("%s job: showing the result failed", self.name)
            self.error = f"{type(exc).__name__}: {exc}"
            self._on_error(self.error)

