"""The live robustness map: the on-screen preset over a coarse pose grid, recomputed in the
background after every change, in a worker process of its own.

:class:`LiveMap` keeps one long-lived spawned child (the kernel is loaded once, so a map costs its
runs only) and one thread of the server that talks to it. :meth:`LiveMap.submit` records the
newest request and returns at once (a GUI callback never waits). The thread sends a request once
no newer one came for ``debounce_s``; while the child computes, a newer request sent to it makes
the child stop the current map at its next progress poll and start the newer one (the pipe has
data: :func:`_serve`), so a burst of changes computes its last one. A result is shown only if it
is of the newest request; ``counts`` says what was sent, finished, superseded and shown.

The live run never waits for it: the child runs on its own core (a thread here shared the
server's interpreter lock with the live run; see app/runtime/processes.py) and the thread only
blocks on the pipe.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from handeye_core.params import Preset

from app.runtime.processes import SPAWN, ChildProcess

log = logging.getLogger(__name__)

#: Quiet time after the last change before a map is computed, s.
DEBOUNCE_S = 0.15
#: Request ids whose submit time, and shown ids, are kept (the newest): a drag of a slider
#: submits a request per step, for as long as the dashboard runs.
KEEP_IDS = 64


@dataclass(frozen=True)
class MapRequest:
    """One map: the preset over yaw x pitch (deg, at its nominal distance), runs of duration_s."""

    id: int
    preset: Preset
    yaw: tuple[float, ...]
    pitch: tuple[float, ...]
    duration_s: float
    seeds: int = 1


@dataclass
class MapResult:
    """A computed map: rms[p, y] (NaN where not caught or out of view) and state[p, y] as the
    study's PresetMap, its summary (worst, median, caught ...), and how long the runs took."""

    id: int
    yaw: tuple[float, ...]
    pitch: tuple[float, ...]
    rms: np.ndarray
    state: np.ndarray
    summary: dict
    compute_s: float
    cpu_s: float = 0.0  # CPU seconds of the worker for it (the wall time on an idle core)
    submitted_at: float = 0.0  # time.monotonic() of its submit (in this process)
    shown_at: float = 0.0


def compute_map(req: MapRequest, stop: Callable[[], bool] = lambda: False) -> MapResult | None:
    """The study of ``req`` (None when ``stop()`` turned True before it ended)."""
    from handeye_core.study import StudyPreset, StudySpec, run_study

    t0, c0 = time.perf_counter(), time.process_time()
    spec = StudySpec([StudyPreset("live", req.preset)], req.yaw, req.pitch, None, req.seeds,
                     req.duration_s)
    result, runs = run_study(spec, progress=lambda _f: stop())
    if runs.stopped or result.stopped or len(result.rows) < spec.runs:
        return None
    m = result.maps()[0]
    return MapResult(req.id, req.yaw, req.pitch, m.rms[0], m.state[0], m.summary(),
                     time.perf_counter() - t0, time.process_time() - c0)


def _serve(requests, results, compute: Callable[..., object] | None = None) -> None:  # noqa: ANN001
    """The child: compute each request, the newest first; a newer one arriving stops the current.
    ``compute(request, stop)`` (default :func:`compute_map`) returns the result, or None when
    ``stop()`` turned True; a module-level function, so a spawned child can be handed it."""
    compute = compute or compute_map
    from handeye_core.batch import run_batch
    from handeye_core.jit import mute_compile_notice
    from handeye_core.presets import load_builtin

    mute_compile_notice()  # the terminal said "ready" already: a "compiling" line would confuse

    try:  # load the compiled kernel now, not on the first map
        warm = load_builtin("paper-simulation").model_copy()
        from handeye_core.sweep import with_values
        run_batch([with_values(warm, {"scenario.duration_s": 0.2})])
    except Exception:  # noqa: BLE001 - the first map then pays for it
        pass
    results.send(("ready", None))
    while True:
        req = requests.recv()
        while requests.poll():  # only the newest counts
            req = requests.recv()
        if req is None:
            return
        try:
            out = compute(req, stop=requests.poll)
        except Exception as exc:  # noqa: BLE001 - shown to the user as one line
            results.send(("error", (req.id, f"{type(exc).__name__}: {exc}")))
            continue
        results.send(("superseded", req.id) if out is None else ("done", out))


@dataclass
class Counts:
    sent: int = 0
    done: int = 0
    superseded: int = 0
    shown: int = 0
    shown_ids: deque[int] = field(default_factory=lambda: deque(maxlen=KEEP_IDS))  # the newest


class LiveMap:
    """The worker process and the thread feeding it (see the module docstring).

    ``compute`` is what the child computes for a request (default :func:`compute_map`; the live
    margins hand theirs, app/runtime/live_margins.py); a result carries the request's ``id``, and
    ``submitted_at`` and ``shown_at`` are set on it here. ``what`` names the view in messages.
    """

    def __init__(self, on_result: Callable[[MapResult], None],
                 on_error: Callable[[str], None], debounce_s: float = DEBOUNCE_S,
                 compute: Callable[..., object] | None = None,
                 name: str = "handeye-robustness-map", what: str = "the robustness map"):
        self.on_result, self.on_error, self.debounce_s = on_result, on_error, debounce_s
        self.compute, self.name, self.what = compute, name, what
        self._latest_key: tuple | None = None
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._latest: MapRequest | None = None
        self._latest_at = 0.0
        self._sent_id = -1
        self._next_id = 0
        self.shown_id = -1
        self.counts = Counts()
        self.ready = threading.Event()
        self._thread: threading.Thread | None = None
        self._proc: ChildProcess | None = None
        self._closing = False
        self._submitted: dict[int, float] = {}  # request id -> submit time (the KEEP_IDS newest)
        self._start_lock = threading.Lock()  # one worker, however many threads submit at once

    @property
    def up_to_date(self) -> bool:
        with self._lock:
            return self._latest is None or self.shown_id == self._latest.id

    @property
    def latest_id(self) -> int:
        with self._lock:
            return -1 if self._latest is None else self._latest.id

    def submit(self, preset: Preset, yaw: tuple[float, ...], pitch: tuple[float, ...],
               duration_s: float, seeds: int = 1) -> int:
        """Ask for the map of ``preset`` (returns at once); its request id. The same request as
        the newest one (an echo of a control, a confirmation) asks for nothing new."""
        key = (preset, tuple(yaw), tuple(pitch), float(duration_s), int(seeds))
        return self.submit_request(key, lambda rid: MapRequest(rid, *key))

    def submit_request(self, key: tuple, build: Callable[[int], object]) -> int:
        """Ask for ``build(request id)`` (returns at once); its id. A request of the same ``key``
        as the newest one (an echo of a control, a confirmation) asks for nothing new."""
        with self._lock:
            last = self._latest
            if last is not None and self._latest_key == key:
                return last.id
            rid = self._next_id
            self._next_id += 1
            self._latest = build(rid)  # type: ignore[assignment]
            self._latest_key = key
            self._latest_at = time.monotonic()
            self._submitted[rid] = self._latest_at
            while len(self._submitted) > KEEP_IDS:
                del self._submitted[next(iter(self._submitted))]  # the oldest
        with self._start_lock:
            self._ensure_started()
        self._wake.set()
        return rid

    def cancel(self) -> None:
        """Forget the pending request (the map was turned off); a running map is let finish."""
        with self._lock:
            self._latest = None
            self._latest_key = None

    def _ensure_started(self) -> None:
        """Start the worker and its thread unless they run (under ``_start_lock``); a worker
        whose thread has ended (it died) is stopped first."""
        if self._thread is not None and self._thread.is_alive():
            return
        if self._proc is not None:
            self._proc.stop(lambda: self._req_send.send(None), deadline_s=2.0)
        self._closing, self._sent_id = False, -1
        req_recv, self._req_send = SPAWN.Pipe(duplex=False)
        self._res_recv, res_send = SPAWN.Pipe(duplex=False)
        self._proc = ChildProcess(_serve, (req_recv, res_send, self.compute),
                                  name=self.name).start()
        req_recv.close()
        res_send.close()
        self._thread = threading.Thread(target=self._loop, name=self.name, daemon=True)
        self._thread.start()

    def _loop(self) -> None:
        while not self._closing:
            self._receive()
            with self._lock:
                req, at = self._latest, self._latest_at
            if req is not None and req.id != self._sent_id:
                wait = at + self.debounce_s - time.monotonic()
                if wait > 0:
                    self._wake.wait(min(wait, 0.05))
                    self._wake.clear()
                    continue
                try:
                    self._req_send.send(req)
                except (OSError, ValueError):
                    return
                self._sent_id = req.id
                self.counts.sent += 1
                continue
            self._wake.wait(0.05)
            self._wake.clear()

    def _receive(self) -> None:
        try:
            while self._res_recv.poll():
                kind, payload = self._res_recv.recv()
                if kind == "ready":
                    self.ready.set()
                elif kind == "superseded":
                    self.counts.superseded += 1
                elif kind == "error":
                    rid, text = payload
                    if rid == self.latest_id:
                        self.on_error(text)
                elif kind == "done":
                    self.counts.done += 1
                    if payload.id == self.latest_id:
                        with self._lock:
                            payload.submitted_at = self._submitted.get(payload.id, 0.0)
                        payload.shown_at = time.monotonic()
                        self.shown_id = payload.id
                        self.counts.shown += 1
                        self.counts.shown_ids.append(payload.id)
                        try:
                            self.on_result(payload)
                        except Exception:  # noqa: BLE001 - keep serving; logged
                            log.exception("showing %s failed", self.what)
                    else:
                        self.counts.superseded += 1
        except (EOFError, OSError):
            if not self._closing:
                self.on_error(f"the worker process of {self.what} ended; turn it off and on "
                              "to restart it")
            self._closing = True

    def close(self) -> None:
        self._closing = True
        self._wake.set()
        if self._thread is not None:
            self._thread.join(2.0)
        with self._start_lock:
            if self._proc is not None:
                self._proc.stop(lambda: self._req_send.send(None), deadline_s=2.0)
