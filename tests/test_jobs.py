"""app.runtime.jobs: one job of a kind at a time, stop flag, errors handed on (not swallowed)."""

from __future__ import annotations

import pytest

import threading

from app.runtime.jobs import Job


def test_one_at_a_time_stop_and_result() -> None:
    done, errors = [], []
    gate = threading.Event()
    job = Job("t", done.append, errors.append)

    def work(j: Job) -> str:
        gate.set()
        while not j.stop_requested:
            threading.Event().wait(0.005)
        return "stopped"

    assert job.start(work)
    gate.wait(5)
    assert not job.start(work)  # refused while running
    job.stop()
    assert job.wait(5)
    assert done == ["stopped"] and errors == [] and job.result == "stopped"


@pytest.mark.parametrize("exc,line", [
    (ValueError("bad grid"), "bad grid"),  # a refusal: its own words
    (RuntimeError("broken"), "RuntimeError: broken"),  # a bug: its type says so
])
def test_an_exception_is_reported(exc, line) -> None:
    done, errors = [], []
    job = Job("t", done.append, errors.append)

    def work(_j: Job) -> None:
        raise exc

    assert job.start(work)
    assert job.wait(5)
    assert done == [] and errors == [line] and job.error == errors[0]


def test_on_start_runs_before_the_work_even_when_the_work_fails_at_once() -> None:
    order: list[str] = []
    job = Job("t", on_done=lambda r: order.append("done"), on_error=lambda e: order.append("error"))

    def work(_job: Job) -> None:
        raise RuntimeError("at once")

    assert job.start(work, on_start=lambda: order.append("shown"))
    assert job.wait(10.0)
    assert order == ["shown", "error"]
