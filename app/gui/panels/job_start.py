"""Starting a panel's background job (sweep, tune, study): the one way each panel's Run button
checks its input and refuses a second job of its kind.

``start_job`` builds the request (a ``PresetError`` is shown to the tab as "<What> refused" with
its problems), then starts the :class:`~app.runtime.jobs.Job` with the request, or tells the tab
that one is already running. Nothing is started unless both pass. ``show_failure`` is the one
way a failed job is shown: the panel's buttons back to idle, the progress bar hidden, the error
in the panel's status and to every tab.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar

from handeye_core.presets import PresetError

from app.gui.widgets.notify import notify, notify_all
from app.runtime.jobs import Job

R = TypeVar("R")


def start_job(client: Any, job: Job, what: str, request: Callable[[], R],
              work: Callable[[Job, R], Any], show_start: Callable[[R], None],
              busy: str) -> bool:
    """Start ``work(job, request())`` in ``job``'s thread (``show_start(request)`` first); False,
    with a "<what> refused" notification to ``client``, when the request is invalid or the job
    runs already (``busy`` says so)."""
    try:
        req = request()
    except PresetError as exc:
        notify(client, f"{what} refused", "\n".join(exc.problems), ok=False)
        return False
    if not job.start(lambda j: work(j, req), lambda: show_start(req)):
        notify(client, f"{what} refused", busy, ok=False)
        return False
    return True


def show_failure(server: Any, run_button: Any, stop_button: Any, progress: Any, status: Any,
                 title: str, text: str) -> None:
    """A job failed: Run enabled, Stop disabled, no progress bar, ``title`` and ``text`` in the
    status and notified to every tab."""
    run_button.disabled, stop_button.disabled = False, True
    progress.visible = False
    status.content = f"**{title}**: {text}"
    notify_all(server, title, text, ok=False)


__all__ = ["show_failure", "start_job"]
