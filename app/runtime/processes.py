"""Long computations of the dashboard in a child process, so they get a core of their own.

A tuning run in a thread of the server shares the server's interpreter lock with the live run, the
render loop and viser's callbacks: on this 2-core machine it got a small, varying share of one
core (a 15 s budget could end before the first generation). In a child process (spawned: never a
fork of a threaded server) it runs at full speed on the other core. :func:`run_in_process` runs a
module-level function there, forwards its progress reports to the caller and passes a stop request
back; an error in the child comes back as a RuntimeError with the child's one-line message.
"""

from __future__ import annotations

import multiprocessing
import time
import traceback
from collections.abc import Callable
from typing import Any

_REPORT_EVERY_S = 0.2  # progress reports sent up from the child, at most this often


def run_in_process(target: Callable[..., Any], args: tuple, *,
                   on_progress: Callable[[Any], None], stop_requested: Callable[[], bool],
                   poll_s: float = 0.1) -> Any:
    """``target(*args, report=..., should_stop=...)`` in a spawned child; returns its result.

    ``report(x)`` in the child calls ``on_progress(x)`` here (throttled); ``should_stop()`` in
    the child turns True once ``stop_requested()`` does here. The child ends with the call.
    """
    ctx = multiprocessing.get_context("spawn")
    receive, send = ctx.Pipe(duplex=False)
    stop = ctx.Event()
    proc = ctx.Process(target=_child, args=(target, args, send, stop), name="handeye-worker",
                       daemon=True)
    proc.start()
    send.close()  # the child holds the sending end: EOF here when it is gone
    try:
        while True:
            if stop_requested():
                stop.set()
            if not receive.poll(poll_s):
                if not proc.is_alive() and not receive.poll():
                    raise RuntimeError(f"the worker process ended without a result "
                                       f"(exit code {proc.exitcode})")
                continue
            try:
                kind, payload = receive.recv()
            except EOFError:
                raise RuntimeError(f"the worker process ended without a result (exit code "
                                   f"{proc.exitcode})") from None
            if kind == "progress":
                on_progress(payload)
            elif kind == "done":
                return payload
            else:
                raise RuntimeError(payload)
    finally:
        stop.set()
        receive.close()
        proc.join(5.0)
        if proc.is_alive():
            proc.kill()
            proc.join(1.0)


def error_line(exc: BaseException) -> str:
    """A failure as the one line a person reads: a refusal of the core (PresetError and other
    ValueErrors, a tune that met no hard limit) is its own words; anything else is a bug, so it
    keeps its type."""
    from handeye_core.tune import TuneInfeasible

    if isinstance(exc, (ValueError, TuneInfeasible)) and str(exc):
        return str(exc).strip()
    return "".join(traceback.format_exception_only(type(exc), exc)).strip()


def _child(target: Callable[..., Any], args: tuple, send: Any, stop: Any) -> None:
    last = [0.0]

    def report(payload: Any) -> None:
        now = time.monotonic()
        if now - last[0] >= _REPORT_EVERY_S:
            last[0] = now
            send.send(("progress", payload))

    try:
        result = target(*args, report=report, should_stop=stop.is_set)
        send.send(("done", result))
    except BaseException as exc:  # every failure reaches the parent as one line
        send.send(("error", error_line(exc)))
    finally:
        send.close()
