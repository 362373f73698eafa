"""The controls of a panel's background job (sweep, tune, study): Run, Stop, progress, status.

One widget holds the steps every job panel had written out: start (check the request, refuse a
second job of the kind, show the run: Run off, Stop on, progress at 0), progress (one throttle
for all, at most every PROGRESS_PERIOD_S, and the job's Stop polled at every report), done (Run
back on, Stop off, progress full, then the panel shows the result) and failure (the buttons back,
the progress bar hidden, the error in the status and to every tab).

Threads: :meth:`start` runs in a GUI callback; :meth:`report` and the done / failure steps in the
job's own thread (:class:`~app.runtime.jobs.Job`). viser handle writes are thread-safe; the
throttle's clock is the one field both sides touch, behind its own lock.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any, TypeVar

import viser

from handeye_core.presets import PresetError

from app.gui.widgets.notify import notify, notify_all
from app.runtime.jobs import Job

R = TypeVar("R")

PROGRESS_PERIOD_S = 0.2  # the progress bar and status are redrawn at most this often


class JobControls:
    """Run / Stop buttons, a progress bar and a status line around one :class:`Job`."""

    def __init__(self, gui: viser.GuiApi, server: Any, name: str, *, run: str, stop: str,
                 busy: str, failed: str, on_done: Callable[[Any], None],
                 run_icon: Any = viser.Icon.PLAYER_PLAY, status: str = ""):
        self.server, self.busy, self.failed = server, busy, failed
        self._on_done = on_done
        self.run_button = gui.add_button(run, icon=run_icon)
        self.stop_button = gui.add_button(stop, icon=viser.Icon.PLAYER_STOP, disabled=True)
        self.progress = gui.add_progress_bar(0.0, visible=False)
        self.status = gui.add_markdown(status)
        self.job = Job(name, self._done, self._failure)
        self._lock = threading.Lock()
        self._last_report = -float("inf")
        self.stop_button.on_click(lambda _e: self.job.stop())

    def start(self, client: Any, what: str, request: Callable[[], R],
              work: Callable[[Job, R], Any], show_start: Callable[[R], str]) -> bool:
        """Start ``work(job, request())`` in the job's thread; False, with a "<what> refused"
        notification to ``client``, when the request is invalid (its PresetError's problems) or
        the job runs already. ``show_start(request)`` readies the panel and returns the status
        line shown while the job starts."""
        try:
            req = request()
        except PresetError as exc:
            notify(client, f"{what} refused", "\n".join(exc.problems), ok=False)
            return False

        def shown() -> None:
            text = show_start(req)
            with self._lock:
                self._last_report = -float("inf")
            self.run_button.disabled, self.stop_button.disabled = True, False
            self.progress.value, self.progress.visible = 0.0, True
            self.status.content = text

        if not self.job.start(lambda j: work(j, req), shown):
            notify(client, f"{what} refused", self.busy, ok=False)
            return False
        return True

    def report(self, fraction: float, status: str | Callable[[], str] | None = None) -> bool:
        """(job thread) Show ``fraction`` done (and ``status``, text or a function giving it)
        at most every PROGRESS_PERIOD_S; returns True once Stop was pressed."""
        now = time.monotonic()
        with self._lock:
            due = now - self._last_report >= PROGRESS_PERIOD_S
            if due:
                self._last_report = now
        if due:
            self.progress.value = round(100.0 * min(1.0, max(0.0, fraction)), 1)
            if status is not None:
                self.status.content = status() if callable(status) else status
        return self.job.stop_requested

    def _done(self, result: Any) -> None:
        self.run_button.disabled, self.stop_button.disabled = False, True
        self.progress.value = 100.0
        self._on_done(result)

    def _failure(self, text: str) -> None:
        self.run_button.disabled, self.stop_button.disabled = False, True
        self.progress.visible = False
        self.status.content = f"**{self.failed}**: {text}"
        notify_all(self.server, self.failed, text, ok=False)


class JobPanel:
    """A panel with one background job: its Run / Stop buttons, progress bar, status line and
    job are those of its :class:`JobControls` (``self.job_controls``)."""

    job_controls: JobControls

    run_button = property(lambda self: self.job_controls.run_button)
    stop_button = property(lambda self: self.job_controls.stop_button)
    progress = property(lambda self: self.job_controls.progress)
    status = property(lambda self: self.job_controls.status)
    job = property(lambda self: self.job_controls.job)
