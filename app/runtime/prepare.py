"""Preparing the simulation at server start: the start preset's kernel first, the rest later.

The compiled kernel (handeye_core.kernel) is compiled by numba on first use and cached on disk.
On a fresh install that takes seconds (COLD_COMPILE_CPU_S of CPU for one law, more on a busy
machine). The live run does not wait for it: its tracks step with the
kernel's interpreted twin (handeye_core.interpret: the same source, the same bits) until the
compiled kernel is loaded in this process. :class:`Preparation` starts at server start, in a
thread:

1. the kernel for the start preset's law and kinematics only (kernel.advance_one: one law, one
   motion), by one frame of a throw-away Simulation of that preset: compiled in a spawned child
   when numba's cache does not hold it (so the compiler does not take the web server's
   interpreter lock), then loaded here; the page says it is compiling, with an estimate, while
   the run already plays; the terminal prints a "ready" line when done. When numba's cache holds
   it already and ``defer_cached`` is set (``serve``), the load waits for :meth:`view_up` (the
   dashboard calls it once the first tab has had time to draw its first view): loading it takes
   the interpreter lock for a fraction of a second, which the first view, stepped interpreted
   meanwhile, needs more;
2. then, when ``rest`` is set (``serve``) and the dashboard asks (:meth:`start_rest`, once the
   first tab is up), the other kernels (every other law of the start kinematics, the batch
   kernels the sweep, tune and study use) in a spawned child process at low priority, so they
   land in numba's cache without taking the server's interpreter lock;
3. any other single-run kernel a track asks for (:meth:`Preparation.ensure`: a law switched to, a
   compared law, the arm switched on), the same way as the first, one at a time; for a MuJoCo
   run the same frame also loads its loop's compiled pieces (handeye_core.mujoco_loop), which the
   track waits for (it has no interpreted twin), so none is compiled on the simulation thread.

Nothing here blocks a caller: :meth:`when_ready` runs a function at once when the first kernel is
ready, else once it is (the terminal's ready line). A kernel that could not be prepared is told
to the listeners of :meth:`on_failure` (the runner: a track that waits for it stops at once with
the reason, rather than after its wait limit).
"""

from __future__ import annotations

import logging
import os
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from handeye_core import kernel as K
from handeye_core.controllers import controller_for
from handeye_core.events import N_EV, pack
from handeye_core.mujoco_loop import uses_mujoco
from handeye_core.params import Preset

from app.runtime.processes import ChildProcess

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
            return (f"**could not compile the simulation** ({self.error}); it runs interpreted "
                    f"(slower, the same results)")
        if self.phase != "preparing":
            return ""
        if not self.compiling:
            return "loading the compiled simulation…"
        left = max(1, round(self.estimate_s - self.elapsed_s))
        return (f"**preparing the simulation** (compiling, first run only, about "
                f"{round(self.estimate_s)} s, {left} s left); it runs interpreted meanwhile, "
                f"with the same results")


def compile_for(preset: Preset) -> None:
    """Compile (or load from numba's cache) the kernel a single run of ``preset`` steps with."""
    from handeye_core.sim import Simulation

    Simulation(preset, record=False).advance(1)


def is_cached(preset: Preset) -> bool:
    """Whether numba's cache already holds the kernel of ``preset``'s law and kinematics."""
    return K.cached_one(*kernel_key(preset))


def compile_in_child(preset: Preset,
                     started: Callable[[ChildProcess], None] = lambda _p: None) -> None:
    """:func:`compile_for` in a spawned child process, into numba's cache on disk: numba's
    compiler holds the interpreter lock for seconds at a time, and in the server's process it
    starved the web server, so the page itself came up late. ``started(process)`` is told the
    child (so it can be stopped)."""
    child = ChildProcess(_compile_at_low_priority, (preset,), name="handeye-prepare").start()
    started(child)
    code = child.join()
    if code != 0:
        raise RuntimeError(f"the compiling process ended with exit code {code}")


def _low_priority() -> None:
    try:
        os.nice(10)
    except (AttributeError, OSError):
        pass


def _compile_at_low_priority(preset: Preset) -> None:
    """:func:`compile_for` for a child process, at low priority: the run does not wait for it
    (it steps interpreted meanwhile), the browser drawing it does, and on 2 cores without a GPU
    a compile at full priority starved the page for seconds."""
    _low_priority()
    compile_for(preset)


def prepare_rest(preset: Preset) -> None:
    """The kernels a session may need after the first run, compiled into numba's cache: every
    other law with the start kinematics, then the batch kernels (sweep, tune, study). For a child
    process at low priority."""
    from handeye_core.batch import run_batch
    from handeye_core.controllers import CONTROLLERS
    from handeye_core.members import PARALLEL_MIN
    from handeye_core.sweep import with_values

    from handeye_core.jit import mute_compile_notice

    _low_priority()
    mute_compile_notice()  # the terminal has said "ready": a "compiling" line would only confuse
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


def prepare_key(preset: Preset) -> tuple[int, int, int, int]:
    """What a track of ``preset`` needs loaded: :func:`kernel_key`, and for a MuJoCo member the
    path of its loop's compiled pieces (mujoco_loop.pieces: 0 none; 1 + 2 x dynamic arm + 4 x
    events), so that a switch to MuJoCo (the same kernel key as the kinematic arm) or a kick
    in a MuJoCo run is prepared too."""
    if not uses_mujoco(preset):
        return (*kernel_key(preset), 0)
    events = pack(np.zeros(N_EV), preset) > 0
    return (*kernel_key(preset), 1 + 2 * (preset.robot.kinematics == "mujoco") + 4 * events)


def kernel_key(preset: Preset) -> tuple[int, int, int]:
    """(law id, kinematics, image mode): what the single-run kernel (kernel.advance_one) is
    compiled for (asked by every track before every step: three lookups)."""
    kin = K.KIN_ARM if preset.robot.kinematics in ("arm", "mujoco") else K.KIN_POINT
    image = 1 if preset.camera.measure == "image" else 0
    return controller_for(preset.controller.kind).law_id, kin, image


class Preparation:
    """The kernels the live run needs, compiled and loaded in a thread from :meth:`start`: the
    start preset's first (its progress is :meth:`state`), then any other a track asks for by
    :meth:`ensure` (a law switched to, a compared law). See the module."""

    def __init__(self, preset: Preset, *, rest: bool = False, defer_cached: bool = False,
                 clock: Callable[[], float] = time.monotonic):
        self.preset = preset
        self.rest = rest
        self._view_up = threading.Event()  # a cached first kernel is loaded once this is set
        if not defer_cached:
            self._view_up.set()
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
        self._children: list[ChildProcess] = []  # the running compiles (under _lock)
        self._stopping = False
        self._rest_started = False
        self._asked = {prepare_key(preset)}  # kernels asked for (queued, prepared or failed)
        self._queue: list[Preset] = []  # presets whose kernel is asked for after the start's
        self._wake = threading.Event()
        self._failure_listeners: list[Callable[[Preset, str], None]] = []

    def on_failure(self, fn: Callable[[Preset, str], None]) -> None:
        """Call ``fn(preset, reason)`` (from the preparing thread) whenever the kernel of
        ``preset`` could not be prepared; that kernel is not asked for again."""
        with self._lock:
            self._failure_listeners.append(fn)

    def _failed(self, preset: Preset, exc: Exception) -> None:
        with self._lock:
            listeners = list(self._failure_listeners)
        for fn in listeners:
            fn(preset, f"{type(exc).__name__}: {exc}")

    def start(self) -> None:
        self._started = self._clock()
        self._thread = threading.Thread(target=self._run, name="handeye-prepare", daemon=True)
        self._thread.start()

    def ensure(self, preset: Preset) -> None:
        """Have the kernel of ``preset``'s law and kinematics prepared too, in the background
        (the tracks of the live run ask before every step, so this is one set lookup when it
        was asked before). Meanwhile the track steps with the interpreted twin."""
        try:
            key = prepare_key(preset)
        except KeyError:  # not a law of the registry: the run reports it itself
            return
        if key in self._asked:
            return
        with self._lock:
            if key in self._asked:
                return
            self._asked.add(key)
            self._queue.append(preset)
        self._wake.set()

    def _load(self, preset: Preset, compiling: Callable[[], None] = lambda: None) -> None:
        """Compile ``preset``'s kernel in a child when numba's cache lacks it, then load it here;
        ``compiling()`` is told when a compile (not a cache load) happens."""
        from numba.core import event as numba_event

        class Listener(numba_event.Listener):
            def on_start(self, event) -> None:
                compiling()

            def on_end(self, event) -> None:
                pass

        if not is_cached(preset):
            compiling()
            compile_in_child(preset, self._adopt)  # then loaded here from the cache
        with numba_event.install_listener("numba:compile", Listener()):
            compile_for(preset)

    def _first_is_compiling(self) -> None:
        self._compiling = True

    def view_up(self) -> None:
        """The first view is up: a first kernel found in numba's cache may be loaded now."""
        self._view_up.set()

    @property
    def waits_for_view(self) -> bool:
        """Whether a cached first kernel still waits for :meth:`view_up`."""
        return not self._view_up.is_set()

    def _run(self) -> None:
        try:
            if not self._view_up.is_set():
                if is_cached(self.preset):
                    self._view_up.wait()
                else:  # a compile (in a child, for seconds) does not wait for the view
                    self._view_up.set()
            if self._stopping:
                return
            self._load(self.preset, self._first_is_compiling)  # the state shown is the first's
            phase, error = "ready", ""
        except Exception as exc:  # shown in the page and the terminal; the run goes on interpreted
            if self._stopping:
                return
            log.exception("preparing the simulation failed")
            phase, error = "failed", f"{type(exc).__name__}: {exc}"
            self._failed(self.preset, exc)
        if self._stopping:  # the dashboard is closing: start nothing more (a map worker)
            return
        with self._lock:
            self._phase, self._error = phase, error
            self._took_s = self._clock() - self._started
            waiting, self._waiting = self._waiting, []
        self._done.set()
        for fn in waiting:
            fn()
        while not self._stopping:  # the kernels asked for later, one at a time
            self._wake.wait()
            with self._lock:
                self._wake.clear()
                queue, self._queue = self._queue, []
            for preset in queue:
                if self._stopping:
                    return
                try:
                    self._load(preset)
                except Exception as exc:  # the track goes on with the interpreted twin
                    if not self._stopping:
                        log.exception("preparing the simulation of %s failed",
                                      preset.controller.kind)
                        self._failed(preset, exc)

    def start_rest(self) -> None:
        """With ``rest`` (serve), compile the other kernels (:func:`prepare_rest`) in a child
        process at low priority; once, after the first kernel is ready (the dashboard calls it
        when the first tab is up)."""
        with self._lock:
            if not self.rest or self._rest_started or self._stopping or self._phase != "ready":
                return
            self._rest_started = True
        self._adopt(ChildProcess(prepare_rest, (self.preset,), name="handeye-prepare-rest").start())

    def _adopt(self, child: ChildProcess) -> None:
        """Keep ``child`` to stop it with the rest (from the preparing thread or a tab's); the
        ones that ended are dropped. A child adopted once :meth:`stop` has run is stopped."""
        with self._lock:
            self._children = [c for c in self._children if c.is_alive()] + [child]
            stopping = self._stopping
        if stopping:
            child.stop(deadline_s=5.0)

    def stop(self) -> None:
        """End the compiling child processes that still run (SIGTERM, killed after 5 s), and the
        thread's wait."""
        with self._lock:
            self._stopping = True
            children, self._children = self._children, []
        self._wake.set()
        self._view_up.set()
        for child in children:
            child.stop(deadline_s=5.0)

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
