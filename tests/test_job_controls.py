"""The job-controls widget (app.gui.widgets.job_controls): start, one throttle, done, failure."""

from __future__ import annotations

import threading

from app.gui.widgets.job_controls import PROGRESS_PERIOD_S, JobControls
from handeye_core.presets import PresetError
from helpers import RecordingClient


def controls(server, done: list) -> JobControls:
    server.gui.reset()
    return JobControls(server.gui, server, "demo", run="Run demo", stop="Stop demo",
                       busy="a demo is already running", failed="Demo failed",
                       on_done=done.append)


def test_a_job_runs_reports_at_most_every_period_and_ends_ready(server) -> None:
    done: list = []
    c = controls(server, done)
    client = RecordingClient(server.gui)
    go, reports = threading.Event(), []

    def work(job, req):
        go.wait(10)
        reports.extend(c.report(f, f"at {f}") for f in (0.1, 0.2, 0.3))  # within one period
        return req * 2

    assert c.start(client, "Demo", lambda: 21, work, lambda req: f"starting {req}")
    assert c.run_button.disabled and not c.stop_button.disabled and c.progress.visible
    assert c.status.content == "starting 21" and c.progress.value == 0.0
    assert not c.start(client, "Demo", lambda: 1, work, lambda req: "")  # one at a time
    assert client.notes[-1] == ("Demo refused", "a demo is already running")
    go.set()
    assert c.job.wait(10)
    assert done == [42] and reports == [False, False, False]
    assert c.status.content == "at 0.1"  # the later two came within PROGRESS_PERIOD_S
    assert c.progress.value == 100.0 and not c.run_button.disabled and c.stop_button.disabled
    assert PROGRESS_PERIOD_S > 0


def test_stop_is_seen_at_the_next_report_and_a_failure_is_shown(server) -> None:
    done: list = []
    c = controls(server, done)
    client = RecordingClient(server.gui)
    stopped = threading.Event()

    def work(job, req):
        while not c.report(0.5):
            stopped.wait(0.01)
        raise RuntimeError("the work broke")

    assert c.start(client, "Demo", lambda: None, work, lambda req: "going")
    c.job.stop()
    assert c.job.wait(10)
    assert done == [] and "RuntimeError: the work broke" in c.status.content
    assert "Demo failed" in c.status.content and not c.progress.visible
    assert not c.run_button.disabled and c.stop_button.disabled


def test_an_invalid_request_starts_nothing(server) -> None:
    c = controls(server, [])
    client = RecordingClient(server.gui)

    def bad():
        raise PresetError(["Budget s: must be > 0 (got 0)"])

    assert not c.start(client, "Demo", bad, lambda job, req: None, lambda req: "")
    assert client.notes[-1] == ("Demo refused", "Budget s: must be > 0 (got 0)")
    assert not c.run_button.disabled and not c.job.running
