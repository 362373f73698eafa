"""Calls into a device's library that must not hang the rig or print over it (ur-rtde for the UR,
OpenCV for a camera): :class:`BoundedCalls` runs them on a worker thread, each waited for at
most a deadline; :func:`captured_output` keeps the C++ prints of a call off the terminal (fd 1
and 2), for the log."""

from __future__ import annotations

import os
import queue
import sys
import tempfile
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any


@contextmanager
def captured_output() -> Iterator[list[str]]:
    """Send fd 1 and 2 to a temporary file for a while (ur-rtde's C++ and OpenCV print there);
    the lines are in the yielded list afterwards."""
    lines: list[str] = []
    sys.stdout.flush()
    sys.stderr.flush()
    with tempfile.TemporaryFile() as tmp:
        saved = os.dup(1), os.dup(2)
        os.dup2(tmp.fileno(), 1)
        os.dup2(tmp.fileno(), 2)
        try:
            yield lines
        finally:
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            os.close(saved[0])
            os.close(saved[1])
            tmp.seek(0)
            lines += [ln for ln in tmp.read().decode(errors="replace").splitlines() if ln.strip()]


class BoundedCalls:
    """Calls run on one worker thread and waited for at most a timeout each. A call that does
    not return in time is left running; every later call fails at once, saying which."""

    def __init__(self, name: str, device: str = "the device"):
        self.device = device  # what the calls go to, in the errors ("the UR")
        self._jobs: queue.Queue = queue.Queue()
        self.stuck: str | None = None
        threading.Thread(target=self._work, name=name, daemon=True).start()

    def _work(self) -> None:
        while (job := self._jobs.get()) is not None:
            fn, args, box, done = job
            try:
                box.append((True, fn(*args)))
            except BaseException as exc:  # noqa: BLE001 (handed to the caller)
                box.append((False, exc))
            done.set()

    def __call__(self, timeout_s: float, fn: Callable[..., Any], *args: Any) -> Any:
        name = getattr(fn, "__name__", "a call")
        if self.stuck is not None:
            raise TimeoutError(f"{self.stuck} to {self.device} has not returned")
        box: list[tuple[bool, Any]] = []
        done = threading.Event()
        self._jobs.put((fn, args, box, done))
        if not done.wait(timeout_s):
            self.stuck = name
            raise TimeoutError(f"{name} to {self.device} did not return within "
                               f"{timeout_s:g} s")
        ok, value = box[0]
        if not ok:
            raise value
        return value

    def close(self) -> None:
        self._jobs.put(None)
