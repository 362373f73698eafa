"""Preparing the simulation at server start: the start preset's kernel first, the rest later.

The compiled kernel (handeye_core.kernel) is compiled by numba on first use and cached on disk.
On a fresh install that took 13.6 s, and it used to start only when the first tab connected, with
nothing on the page to say so. :class:`Preparation` starts at server start, in a thread:

1. the kernel for the start preset's law and kinematics only (kernel.advance_one: one law, one
   motion), by one frame of a throw-away Simulation of that preset: compiled in a spawned child
   when numba's cache does not hold it (so the compiler does not take the web server's
   interpreter lock while the page loads), then loaded here; the page shows "preparing the
   simulation" with an estimate meanwhile, the terminal a "ready" line when done;
2. then, when ``rest`` is set (``serve``), the other kernels (every other law of the start
   kinematics, the batch kernels the sweep, tune and study use) in a spawned child process at low
   priority, so they land in numba's cache without taking the server's interpreter lock.

Nothing here blocks a caller: :meth:`when_ready` runs a function at once when ready, else once
the preparation ends (the first tab's Play, --autoplay, the Play button).
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from handeye_core.params import Preset

log = logging.getLogger(__name__)

#: CPU seconds numba took to compile one law's kernel from an empty cache (benchmarks/
#: bench_cold_start.py: 7.4 CPU-s for ADRC with point kinematics, under load); the estimate
#: shown is this scaled by how busy the machine is.
COLD_COMPILE_CPU_S = 7.4 + 1.5  # + the compiling child's start (spawn, imports)


def estimate_s(cpu_s: float = COLD_COMPILE_CPU_S, load: float | None = None,
               cores: int | None = None) -> float:
    """Wall seconds a compile of ``cpu_s`` CPU seconds takes when ``load`` runnable processes
    share ``cores`` cores (one core to ourselves when the machine is not full)."""
    if load is None:
        load = os.getloadavg()[0] if hasattr(os, "getloadavg") else 0.0
    cores = cores or os.cpu_count() or 1
    share = min(1.0, cores / max(load + 1.0, 1.0))
    return cpu_s / share


@dataclass(frozen=True)
class PrepState:
    """What the preparation is doing: ``phase`` is preparing, ready or failed."""

    phase: str
    compiling: bool  # numba is compiling (a cold cache), not only loading its cache
    elapsed_s: float
    estimate_s: float
    error: str = ""

    @property
    def fraction(self) -> float:
        """Progress 0..1 of the estimate (0.95 at most until done)."""
        if self.phase != "preparing":
            return 1.0
        return min(0.95, self.elapsed_s / max(self.estimate_s, 1e-9))

    def text(self) -> str:
        """The page's line for it ("" when ready)."""
        if self.phase == "failed":
            return f"**could not prepare the simulation**: {self.error}"
        if self.phase != "preparing":
            return ""
        if not self.compiling:
            return "loading the simulation…"
        left = max(1, round(self.estimate_s - self.elapsed_s))
        return (f"**preparing the simulation**, first run only, about {round(self.estimate_s)} s "
                f"({left} s left)")


def compile_for(preset: Preset) -> None:
    """Compile (or load from numba's cache) the kernel a single run of ``preset`` steps with."""
    from handeye_core.sim import Simulation

    Simulation(preset, record=False).advance(1)


def is_cached(preset: Preset) -> bool:
    """Whether numba's cache already holds the kernel of ``preset``'s law and kinematics."""
    from handeye_core import kernel as K
    from handeye_core.controllers import controller_for

    kin = K.KIN_ARM if preset.robot.kinematics == "arm" else K.KIN_POINT
    return K.cached_one(controller_for(preset.controller.kind).law_id, kin)


def compile_in_child(preset: Preset, started: Callable[[object], None] = lambda _p: None) -> None:
    """:func:`compile_for` in a spawned child process, into numba's cache on disk: numba's
    compiler holds the interpreter lock for seconds at a time, and in the server's process it
    starved the web server, so the page itself came up late. ``started(process)`` is told the
    child (so it can be stopped)."""
    ctx = multiprocessing.get_context("spawn")
    child = ctx.Process(target=compile_for, args=(preset,), name="handeye-prepare", daemon=True)
    child.start()
    started(child)
    child.join()
    if child.exitcode != 0:
        raise RuntimeError(f"the compiling process ended with exit code {child.exitcode}")


def prepare_rest(preset: Preset) -> None:
    """The kernels a session may need after the first run, compiled into numba's cache: every
    other law with the start kinematics, then the batch kernels (sweep, tune, study). For a child
    process at low priority."""
    from handeye_core.batch import run_batch
    from handeye_core.controllers import CONTROLLERS
    from handeye_core.members import PARALLEL_MIN
    from handeye_core.sweep import with_values

    try:
        os.nice(10)
    except (AttributeError, OSError):
        pass
    # The terminal has said "ready": numba's "compiling" notice from here would only confuse.
    sys.stderr = open(os.devnull, "w")  # noqa: SIM115 (for the life of this child)
    short = with_values(preset, {"scenario.duration_s": 0.1})
    for kind in CONTROLLERS:
        if kind != preset.controller.kind:
            try:
                compile_for(with_values(short, {"controller.kind": kind}))
            except Exception as exc:  # a law this preset cannot run (e.g. missing gains)
                log.debug("not prepared: %s (%s)", kind, exc)
    run_batch([with_values(short, {"noise.seed": s}) for s in range(PARALLEL_MIN)])
    run_batch([short, with_values(short, {"controller.kind": next(
        k for k in CONTROLLERS if k != preset.controller.kind)})])


class Preparation:
    """The start preset's kernel, compiled in a thread from :meth:`start` (see the module)."""

    def __init__(self, preset: Preset, *, rest: bool = False,
                 clock: Callable[[], float] = time.monotonic):
        self.preset = preset
        self.rest = rest
        self._clock = clock
        self._lock = threading.Lock()
        self._phase = "preparing"
        self._compiling = False
        self._error = ""
        self._started = clock()
        self._took_s: float | None = None
        self._estimate = estimate_s()
        self._waiting: list[Callable[[], None]] = []
        self._done = threading.Event()
        self._thread: threading.Thread | None = None
        self._child: multiprocessing.process.BaseProcess | None = None
        self._stopping = False

    def start(self) -> None:
        self._started = self._clock()
        self._thread = threading.Thread(target=self._run, name="handeye-prepare", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        from numba.core import event as numba_event

        prep = self

        class Listener(numba_event.Listener):
            def on_start(self, event) -> None:
                prep._compiling = True

            def on_end(self, event) -> None:
                pass

        try:
            if not is_cached(self.preset):
                self._compiling = True
                compile_in_child(self.preset, self._set_child)  # then loaded here from the cache
            with numba_event.install_listener("numba:compile", Listener()):
                compile_for(self.preset)
            phase, error = "ready", ""
        except Exception as exc:  # shown in the page and the terminal; the run reports it too
            if self._stopping:
                return
            log.exception("preparing the simulation failed")
            phase, error = "failed", f"{type(exc).__name__}: {exc}"
        with self._lock:
            self._phase, self._error = phase, error
            self._took_s = self._clock() - self._started
            waiting, self._waiting = self._waiting, []
        self._done.set()
        for fn in waiting:
            fn()
        if self.rest and phase == "ready":
            self._start_rest()

    def _set_child(self, child) -> None:
        self._child = child

    def _start_rest(self) -> None:
        if self._stopping:
            return
        ctx = multiprocessing.get_context("spawn")
        self._child = ctx.Process(target=prepare_rest, args=(self.preset,),
                                  name="handeye-prepare-rest", daemon=True)
        self._child.start()

    def stop(self) -> None:
        """End a compiling child process, if one still runs."""
        self._stopping = True
        child = self._child
        if child is not None and child.is_alive():
            child.terminate()
            child.join(5.0)

    def wait(self, timeout: float | None = None) -> bool:
        return self._done.wait(timeout)

    @property
    def took_s(self) -> float | None:
        """Seconds the first kernel took (None while preparing)."""
        return self._took_s

    def state(self) -> PrepState:
        with self._lock:
            end = self._clock() if self._took_s is None else self._started + self._took_s
            return PrepState(self._phase, self._compiling, end - self._started, self._estimate,
                             self._error)

    def when_ready(self, fn: Callable[[], None]) -> bool:
        """Run ``fn`` now if the preparation has ended, else when it does; True if deferred."""
        with self._lock:
            if self._phase == "preparing":
                self._waiting.append(fn)
                return True
        fn()
        return False
