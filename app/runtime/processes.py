"""Child processes: one way to start and stop them, and long computations of the dashboard in one.

:class:`ChildProcess` is every child of the app (a tuning job, the live map's worker, the kernel
compiles, the rig's loop): spawned (never a fork of a threaded server) and stopped one way: ask it
(its own stop request: an event, a message, SIGTERM), wait for it up to a deadline, then kill it.
A child that ignores the request is gone within the deadline all the same. A child ignores
Ctrl-C (SIGINT): the terminal sends it to the whole process group, and the parent, which handles
it, stops its children in order; without this each child printed a KeyboardInterrupt traceback.

A tuning run in a thread of the server shares the server's interpreter lock with the live run, the
render loop and viser's callbacks: on this 2-core machine it got a small, varying share of one
core (a 15 s budget could end before the first generation). In a child process (spawned: never a
fork of a threaded server) it runs at full speed on the other core. :func:`run_in_process` runs a
module-level function there, forwards its progress reports to the caller and passes a stop request
back; an error in the child comes back as a RuntimeError with the child's one-line message.
"""

from __future__ import annotations

import multiprocessing
import signal
import time
import traceback
from collections.abc import Callable
from typing import Any

from handeye_core.errors import PresetError

_REPORT_EVERY_S = 0.2  # progress reports sent up from the child, at most this often
#: The start method of every child: a fork of a server with threads could inherit a held lock.
SPAWN = multiprocessing.get_context("spawn")
#: After a kill, how long to wait for the process to be reaped, s.
_REAP_S = 2.0


def _without_ctrl_c(target: Callable[..., Any], args: tuple) -> Any:
    """In the child: ``target(*args)`` with Ctrl-C ignored (it is the parent's to handle). The
    child starts with SIGINT blocked (:meth:`ChildProcess.start`), so a Ctrl-C during its start-up
    (the imports, seconds) waits; ignored first, then unblocked, it is dropped."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
    return target(*args)


class ChildProcess:
    """A spawned child process running ``target(*args)``, stopped by :meth:`stop`."""

    def __init__(self, target: Callable[..., Any], args: tuple = (), *, name: str):
        self.name = name
        self._process = SPAWN.Process(target=_without_ctrl_c, args=(target, args), name=name,
                                      daemon=True)

    def start(self) -> ChildProcess:
        # A blocked signal stays blocked across fork and exec: the child starts with Ctrl-C held.
        held = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
        try:
            self._process.start()
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, held)
        return self

    @property
    def pid(self) -> int | None:
        return self._process.pid

    @property
    def exitcode(self) -> int | None:
        """The exit code once ended (negative: the signal that ended it); None while it runs."""
        return self._process.exitcode

    @property
    def started(self) -> bool:
        return self._process.pid is not None

    def is_alive(self) -> bool:
        return self._process.is_alive()

    def join(self, timeout: float | None = None) -> int | None:
        """Wait for the child to end (up to ``timeout`` s, None: for ever); its exit code."""
        self._process.join(timeout)
        return self._process.exitcode

    def stop(self, ask: Callable[[], None] | None = None, deadline_s: float = 5.0) -> int | None:
        """End the child: ``ask()`` it to stop (default SIGTERM), wait until ``deadline_s`` has
        passed, then kill it (SIGKILL); its exit code. A child never started is left alone."""
        if not self.started:
            return None
        if self._process.is_alive():
            try:
                (ask or self._process.terminate)()
            except (OSError, ValueError):  # its pipe is already closed: it is on its way out
                pass
            self._process.join(deadline_s)
            if self._process.is_alive():
                self._process.kill()
        self._process.join(_REAP_S)
        return self._process.exitcode


def run_in_process(target: Callable[..., Any], args: tuple, *,
                   on_progress: Callable[[Any], None], stop_requested: Callable[[], bool],
                   poll_s: float = 0.1) -> Any:
    """``target(*args, report=..., should_stop=...)`` in a spawned child; returns its result.

    ``report(x)`` in the child calls ``on_progress(x)`` here (throttled); ``should_stop()`` in
    the child turns True once ``stop_requested()`` does here. The child ends with the call.
    """
    receive, send = SPAWN.Pipe(duplex=False)
    stop = SPAWN.Event()
    proc = ChildProcess(_child, (target, args, send, stop), name="handeye-worker").start()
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
            elif kind == "refused":  # the core's refusal, its problems as data for the caller
                raise PresetError(payload)
            else:
                raise RuntimeError(payload)
    finally:
        receive.close()
        proc.stop(stop.set, deadline_s=5.0)


def error_line(exc: BaseException) -> str:
    """A failure as the one line a person reads: a refusal of the core (PresetError and other
    ValueErrors, a tune that met no hard limit) is its own words; anything else is a bug, so it
    keeps its type."""
    from handeye_core.tune import TuneInfeasible

    if isinstance(exc, (ValueError, TuneInfeasible)) and str(exc):
        return str(exc).strip()
    return "".join(traceback.format_exception_only(type(exc), exc)).strip()


def _child(target: Callable[..., Any], args: tuple, send: Any, stop: Any) -> None:
    from handeye_core.jit import mute_compile_notice

    mute_compile_notice()  # a background job's compile: the terminal said "ready" already
    last = [0.0]

    def report(payload: Any) -> None:
        now = time.monotonic()
        if now - last[0] >= _REPORT_EVERY_S:
            last[0] = now
            send.send(("progress", payload))

    try:
        result = target(*args, report=report, should_stop=stop.is_set)
        send.send(("done", result))
    except PresetError as exc:  # bad input: its problems (Problems pickle), for the caller to word
        send.send(("refused", exc.found))
    except BaseException as exc:  # every other failure reaches the parent as one line
        send.send(("error", error_line(exc)))
    finally:
        send.close()
