"""The simulation thread of the dashboard: one Simulation stepped in real time at a chosen speed.

Callers (GUI callbacks, from any thread) never touch the simulation: they publish a new immutable
:class:`~handeye_core.params.Preset` or a command (play, pause, reset, single step, speed), which
is one reference swap under a small lock. The simulation thread picks them up between two steps,
so a gain change applies at the next step and continues from the current state.

Every change the simulation thread applies (a new preset, a reset, play, pause, speed) is recorded
at that frame boundary in a :class:`~handeye_core.session.SessionRecorder`, with a digest of every
row stepped: "Download session" saves it and ``handeye-dashboard replay`` re-runs it exactly. An
uploaded session is played back (:meth:`Runner.play_session`): its changes are applied through
:func:`~handeye_core.session.apply_change` before the step they were recorded at.

Pacing is in simulation time: every tick adds ``wall seconds x speed`` to the simulated time owed
and advances the compiled kernel (handeye_core.kernel, through Simulation.advance) by chunks of
whole camera frames until it is paid, independent of how often anyone draws. Rows go to a
fixed-size ring buffer; the metrics are the kernel's online metrics, so memory stays flat.

Determinism: commands and parameter changes are applied at the start of a tick, between two
chunks, i.e. at a frame boundary. A headless ``Simulation`` given the same presets with
``set_params`` after the same frame numbers reproduces the live run's rows bit for bit.
A diverged run pauses and posts an event; an exception in the thread pauses, is logged and posted.

An optional comparison ("ghost") run steps in lockstep: a second Simulation of the live preset with
only its ``controller`` section taken from a comparison preset (:func:`ghost_preset`), stepped in
the same thread right after every live step, so both see the same scenario, the same noise
sequence (same seed, one draw per step) and the same live edits of everything but the controller.

Response analysis (as in MATLAB's PID Tuner):

- Every live parameter change applied to the running simulation is recorded once, in the
  session recorder (the one record of applied changes); :attr:`Runner.changes` is its view of
  this run, an :class:`~handeye_core.session.AppliedChange` per key (simulated time, frame, dotted
  key, old and new value): the charts mark them and a "since" summary restarts at each change
  ("since the last change"); the session file and a pinned run's re-run come from the same record.
- :class:`DecimatedHistory` keeps the whole run (not only the chart window) at a bounded size, for
  the full-run view and for pinning.
- :meth:`Runner.pin` keeps the current run as a reference: its start preset, its changes (as
  whole preset snapshots) and its full-run history. At every restart afterwards the reference is
  re-run from t = 0 in lockstep with the live run, replaying the same changes at the same frames,
  so with the same seed it equals the pinned run point for point, and it goes on past the moment it
  was pinned. :meth:`Runner.apply_and_restart` pins (if nothing is pinned) and restarts.
"""

from __future__ import annotations

import logging
import math
import threading
import time
import traceback
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from handeye_core.metrics import compute_metrics
from handeye_core.params import ControllerParams, Preset
from handeye_core.session import (MAX_RUN_CHANGES, AppliedChange, Change, Session,
                                  SessionRecorder, apply_change, preset_changes, share_unchanged)
from handeye_core.sim import DIVERGED, FINISHED, REACHED, RUNNING, Simulation
from handeye_core.trace import COLUMNS, Trace

from handeye_core.live_metrics import LiveSummary

log = logging.getLogger(__name__)

SPEEDS: tuple[float, ...] = (0.25, 0.5, 1.0, 2.0, 5.0, 10.0, 20.0)
MIN_SPEED, MAX_SPEED = 0.05, 100.0
_MAX_WALL_S = 0.25  # a tick never owes more than this much wall time (after a stall, don't race)
_MAX_BUSY_S = 0.03  # stepping stops after this much CPU per tick so commands stay responsive
_CHUNK = 256  # frames stepped between two looks at the clock and two releases of the state lock
_SINCE_PERIOD_S = 0.3  # the "since the last change" metrics are recomputed at most this often
HISTORY_ROWS = 2048  # full-run history: at most this many rows (decimated by a power of two)



class RingBuffer:
    """The last ``capacity`` trace rows, in a preallocated (capacity, columns) float array."""

    def __init__(self, capacity: int, columns: int = len(COLUMNS)):
        if capacity < 1:
            raise ValueError(f"capacity must be >= 1 (got {capacity})")
        self.capacity = capacity
        self.data = np.zeros((capacity, columns))
        self.count = 0  # rows ever appended since the last clear

    def clear(self) -> None:
        self.count = 0

    def append(self, row: tuple[float, ...]) -> None:
        self.data[self.count % self.capacity] = row
        self.count += 1

    def extend(self, rows: np.ndarray) -> None:
        """Append the rows (n, columns) in order."""
        n = len(rows)
        if n >= self.capacity:
            rows = rows[n - self.capacity:]
            start = (self.count + n - self.capacity) % self.capacity
        else:
            start = self.count % self.capacity
        k = len(rows)
        first = min(k, self.capacity - start)
        self.data[start:start + first] = rows[:first]
        self.data[:k - first] = rows[first:]
        self.count += n

    def __len__(self) -> int:
        return min(self.count, self.capacity)

    def latest(self, n: int | None = None, max_rows: int | None = None) -> np.ndarray:
        """The last ``n`` rows (all kept ones by default) in time order, as a copy.

        With ``max_rows``, keep only rows whose absolute index is a multiple of a power-of-two
        stride, so at most about ``max_rows`` remain and the picked samples do not shift from one
        call to the next (a plot decimated this way does not flicker).
        """
        kept = len(self)
        n = kept if n is None else max(0, min(n, kept))
        if n == 0:
            return self.data[:0].copy()
        first = self.count - n  # absolute index of the oldest wanted row
        stride = 1
        if max_rows is not None and max_rows > 0:
            while n / stride > max_rows:
                stride *= 2
        start = -(-first // stride) * stride  # first multiple of stride >= first
        idx = np.arange(start, self.count, stride)
        if idx.size == 0 or idx[-1] != self.count - 1:
            idx = np.append(idx, self.count - 1)  # always end on the newest row
        return self.data[idx % self.capacity]


class DecimatedHistory:
    """The whole run at bounded size: the rows whose frame index is a multiple of ``stride``.

    ``stride`` starts at 1 and doubles (dropping every other kept row) whenever ``max_rows`` rows
    are kept, so a run of any length keeps between max_rows / 2 and max_rows rows, and two runs of
    the same frames keep the same frames (a pinned run and its re-run compare sample for sample).
    """

    def __init__(self, max_rows: int = HISTORY_ROWS, columns: int = len(COLUMNS)):
        if max_rows < 2 or max_rows % 2:
            raise ValueError(f"max_rows must be even and >= 2 (got {max_rows})")
        self.max_rows = max_rows
        self.data = np.zeros((max_rows, columns))
        self.clear()

    def clear(self) -> None:
        self.n = 0  # rows kept
        self.frames = 0  # rows offered since the last clear (the next row's frame index)
        self.stride = 1

    def append(self, row: tuple[float, ...]) -> None:
        if self.frames % self.stride == 0:
            if self.n == self.max_rows:  # keep every other row, take half as many from now on
                half = self.max_rows // 2
                self.data[:half] = self.data[0:self.max_rows:2]
                self.n = half
                self.stride *= 2
            if self.frames % self.stride == 0:
                self.data[self.n] = row
                self.n += 1
        self.frames += 1

    def extend(self, rows: np.ndarray) -> None:
        """Offer the rows (n, columns) of a chunk of frames, in order (same result as appending
        them one by one)."""
        rows = np.asarray(rows)
        first = 0
        while first < len(rows):
            if self.n == self.max_rows:
                half = self.max_rows // 2
                self.data[:half] = self.data[0:self.max_rows:2]
                self.n = half
                self.stride *= 2
            # The next kept frame at or after this one, and how many fit before the next halving.
            skip = (-self.frames) % self.stride
            if first + skip >= len(rows):
                self.frames += len(rows) - first
                return
            take = rows[first + skip::self.stride][:self.max_rows - self.n]
            self.data[self.n:self.n + len(take)] = take
            self.n += len(take)
            used = skip + (len(take) - 1) * self.stride + 1
            self.frames += used
            first += used

    def rows(self) -> np.ndarray:
        """The kept rows in time order, as a copy."""
        return self.data[:self.n].copy()


@dataclass(frozen=True)
class Pinned:
    """A pinned run: what it showed when pinned, and how to run it again from t = 0."""

    start: Preset  # the preset at the run's last restart
    snapshots: tuple[tuple[int, Preset], ...]  # (frame, preset from then on), the run's changes
    changes: tuple[AppliedChange, ...]
    history: np.ndarray  # its full-run history (DecimatedHistory rows) when pinned
    metrics: LiveSummary  # its metrics when pinned
    t_s: float  # how far it had run, s
    replayable: bool  # False when its changes overflowed MAX_RUN_CHANGES (shown as recorded only)


@dataclass(frozen=True)
class ReferenceView:
    """The pinned reference as drawn: re-run in lockstep since the last restart, or as recorded."""

    t_pinned: float  # how far the pinned run had gone when pinned, s
    rerun: bool  # True: rows and metrics come from its re-run in lockstep with the live run
    status: str
    rows: np.ndarray  # the chart window (decimated like RunView.rows)
    history: np.ndarray  # the whole run (DecimatedHistory rows)
    metrics: LiveSummary
    changes: tuple[AppliedChange, ...]  # the pinned run's own changes
    preset: Preset  # the preset it ends with


def ghost_preset(live: Preset, controller: ControllerParams) -> Preset:
    """The comparison run's preset: the live one with only the controller section replaced."""
    # Only the controller changes; the preset's one cross-field rule (frame period vs dt) does
    # not involve it, and ``controller`` comes from a validated preset.
    return live.model_copy(update={"controller": controller})


@dataclass(frozen=True)
class GhostView:
    """A copy of the comparison run (same shape as the live part of RunView)."""

    name: str  # the comparison preset's name
    status: str
    reason: str
    t: float
    preset: Preset
    rows: np.ndarray
    metrics: LiveSummary
    history: np.ndarray | None = None  # its whole run (DecimatedHistory rows)


def run_state(status: str, playing: bool, error: str = "") -> str:
    """The one word for what a run is doing; the status line and the metrics table both show it.

    error / diverged / reached / finished once the run has ended (or failed), else playing or
    paused.
    """
    if error:
        return "error"
    if status != RUNNING:
        return status
    return "playing" if playing else "paused"


@dataclass(frozen=True)
class RunView:
    """A consistent copy of what the runner is doing, for drawing (never mutated)."""

    t: float
    frame: int
    status: str
    reason: str
    playing: bool
    speed: float
    actual_speed: float | None  # measured simulated seconds per wall second
    lagging: bool  # the last tick could not pay all the simulated time owed
    preset: Preset
    rows: np.ndarray  # recent trace rows (decimated), columns of handeye_core.trace.COLUMNS
    metrics: LiveSummary
    q: np.ndarray | None  # arm joint angles (arm kinematics), rad
    error: str  # the last exception of the simulation thread, "" if none
    generation: int  # increments at every reset
    ghost: GhostView | None = None  # the comparison run, if one is chosen
    event_t: float | None = None  # time of reach or divergence (Simulation.event_t), s
    history: np.ndarray | None = None  # the whole run so far (DecimatedHistory rows)
    changes: tuple[AppliedChange, ...] = ()  # the live changes of this run, oldest first
    since: LiveSummary | None = None  # metrics since the last change (None: no change yet)
    reference: ReferenceView | None = None  # the pinned reference, if one is pinned

    @property
    def state(self) -> str:
        """What the run is doing, one word (see :func:`run_state`)."""
        return run_state(self.status, self.playing, self.error)



@dataclass(frozen=True)
class Event:
    """Something the user should be told: kind is diverged, finished, reached, error or info."""

    kind: str
    message: str


class Runner:
    """Owns one Simulation; steps it in a background thread (or by explicit ticks in tests)."""

    def __init__(self, preset: Preset, *, capacity: int = 1 << 15, tick_s: float = 0.005,
                 clock: Callable[[], float] = time.monotonic, name: str = ""):
        self.tick_s = tick_s
        self._clock = clock
        # Lock order, where both are held: _state, then _ctl.
        self._ctl = threading.Lock()  # guards the mailbox (pending preset, commands, speed), error
        self._state = threading.Lock()  # guards the simulation and its buffers
        self._pending: tuple[Preset, bool, str] | None = None  # preset, reset, note
        self._want_reset = False
        self._want_steps = 0
        self._playing = False
        self._speed = 1.0
        self._events: deque[Event] = deque(maxlen=100)
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        # Simulation state (sim thread; read under _state).
        self.preset = preset
        self.sim = Simulation(preset, record=False)
        self.buffer = RingBuffer(capacity)
        self.generation = 0
        self.error = ""
        self._owed_s = 0.0
        self._lagging = False
        self._rate_marks: deque[tuple[float, float]] = deque()  # (wall, sim t) for actual speed
        self._announced = RUNNING
        # Comparison run (sim thread; read under _state). _ghost_pending: (controller, name) or
        # None to remove it, wrapped in a 1-tuple so that "no request" is distinguishable.
        self._ghost_pending: tuple[tuple[ControllerParams, str] | None] | None = None
        self.ghost: Simulation | None = None
        self.ghost_controller: ControllerParams | None = None
        self.ghost_name = ""
        self.ghost_buffer = RingBuffer(capacity)
        self.ghost_history = DecimatedHistory()
        # Response analysis (sim thread; read under _state).
        self.history = DecimatedHistory()
        self._pin_pending: str | None = None  # "pin", "pin-if-none", "unpin" (mailbox, _ctl)
        self.pinned: Pinned | None = None
        self.ref: Simulation | None = None  # the pinned run's re-run (after a restart)
        self._ref_next = 0  # index of the next snapshot to apply to the re-run
        self.ref_buffer = RingBuffer(capacity)
        self.ref_history = DecimatedHistory()
        self._since_cache: tuple | None = None  # ((generation, changes), wall time, summary)
        # The one record of applied changes (sim thread; read under _state): the session file,
        # this run's changes (markers, "since") and a pinned run's re-run all come from it.
        self.session = SessionRecorder(preset, name)
        self._rec_pace = (False, 1.0)  # play state and speed as last recorded
        self._schedule: deque[Change] = deque()  # a session being played back
        # (session,) / (None,): new / (None, preset): a Load
        self._session_pending: tuple[Session | None] | tuple[None, Preset] | None = None
        self._session_name = name

    # -- commands (any thread) --------------------------------------------------------------------
    def publish(self, preset: Preset, reset: bool = False, note: str = "") -> None:
        """Use ``preset`` from the next step on (continuing the run), or restart with it.

        ``note`` names a restart in the session record ("load NAME" keeps the whole preset).
        """
        with self._ctl:
            keep = self._pending if self._pending is not None and self._pending[1] else None
            self._pending = (preset, reset or keep is not None, note or (keep[2] if keep else ""))

    def new_session(self, name: str = "") -> None:
        """Restart the run at t = 0 and begin a new session record from it."""
        with self._ctl:
            self._session_pending = (None,)
            self._session_name = name

    def load(self, preset: Preset, name: str) -> None:
        """Restart at t = 0 with a whole new preset (Load, upload) and begin a new session record
        on it, named ``name``: a session is named after the preset it was recorded on."""
        with self._ctl:
            self._session_pending = (None, preset)
            self._session_name = name
            self._pending = None
            self._want_reset = False

    def play_session(self, session: Session) -> None:
        """Play ``session`` back live: restart from its start preset, apply its changes as recorded.

        The playback itself is recorded as a new session (it replays to the same rows).
        """
        with self._ctl:
            self._session_pending = (session,)
            self._pending = None
            self._want_reset = False

    def set_ghost(self, controller: ControllerParams | None, name: str = "") -> None:
        """Compare with ``controller`` (None: no comparison). Restarts both runs at t = 0.

        Restarting keeps the two runs in lockstep from the same start and noise sequence.
        """
        with self._ctl:
            self._ghost_pending = (None if controller is None else (controller, name),)
            self._want_reset = True

    def pin(self) -> None:
        """Keep the current run as the reference (replacing an earlier one) until :meth:`unpin`."""
        with self._ctl:
            self._pin_pending = "pin"

    def unpin(self) -> None:
        with self._ctl:
            self._pin_pending = "unpin"

    def apply_and_restart(self) -> None:
        """Restart at t = 0 with the parameters now set, against the pinned run (pinning the
        current run first if nothing is pinned), and play."""
        with self._ctl:
            if self._pin_pending != "pin":
                self._pin_pending = "pin-if-none"
            self._want_reset = True
            self._playing = True

    def play(self) -> None:
        """Run in real time x speed. A finished run restarts; a diverged one waits for Reset."""
        with self._ctl:
            self._playing = True

    def pause(self) -> None:
        with self._ctl:
            self._playing = False

    def reset(self) -> None:
        """Restart the scenario from t = 0 with the current parameters (keeps play/pause)."""
        with self._ctl:
            self._want_reset = True

    def step_once(self) -> None:
        """Advance exactly one camera frame (pauses first)."""
        with self._ctl:
            self._playing = False
            self._want_steps += 1

    def set_speed(self, speed: float) -> None:
        """Simulated seconds per wall second, clamped to [0.05, 100]."""
        if not math.isfinite(speed):
            raise ValueError(f"speed must be finite (got {speed})")
        with self._ctl:
            self._speed = min(MAX_SPEED, max(MIN_SPEED, float(speed)))

    def session_snapshot(self) -> Session:
        """The session recorded so far (start preset, applied changes, steps, digest)."""
        with self._state:
            return self.session.session()

    @property
    def changes(self) -> list[AppliedChange]:
        """(state lock held) This run's parameter changes, key by key, oldest first (at most
        MAX_RUN_CHANGES): a view of the one record, the session recorder."""
        return self.session.run_changes

    @property
    def run_start(self) -> Preset:
        """(state lock held) The preset at the last restart."""
        return self.session.run_start

    @property
    def changes_overflow(self) -> bool:
        return self.session.run_overflow

    @property
    def playing(self) -> bool:
        return self._playing

    @property
    def speed(self) -> float:
        return self._speed

    def pop_events(self) -> list[Event]:
        """Events since the last call, oldest first."""
        with self._ctl:
            out = list(self._events)
            self._events.clear()
            return out

    # -- reading (any thread) ---------------------------------------------------------------------
    def view(self, window_s: float = 20.0, max_rows: int = 1000) -> RunView:
        """A copy of the current state with the trace rows of the last ``window_s`` (decimated)."""
        with self._state:
            sim = self.sim
            frames = int(math.ceil(window_s / max(sim.frame_dt, 1e-12))) + 1
            rows = self.buffer.latest(frames, max_rows)
            q = sim.q
            marks = self._rate_marks
            actual = None
            if len(marks) >= 2 and marks[-1][0] - marks[0][0] > 0.2:
                actual = (marks[-1][1] - marks[0][1]) / (marks[-1][0] - marks[0][0])
            ghost = None
            if self.ghost is not None:
                g = self.ghost
                ghost = GhostView(self.ghost_name, g.status, g.reason, g.t, g.preset,
                                  self.ghost_buffer.latest(frames, max_rows), g.summary(),
                                  self.ghost_history.rows())
            with self._ctl:  # lock order: _state, then _ctl
                playing, speed, error = self._playing, self._speed, self.error
            return RunView(
                t=sim.t, frame=sim.frame, status=sim.status, reason=sim.reason,
                playing=playing, speed=speed, actual_speed=actual,
                lagging=self._lagging, preset=self.preset, rows=rows,
                metrics=sim.summary(), q=q, error=error,
                generation=self.generation, ghost=ghost, event_t=sim.event_t,
                history=self.history.rows(), changes=tuple(self.changes),
                since=self._since(), reference=self._reference_view(rows, frames, max_rows))

    def _since(self) -> LiveSummary | None:
        """(state lock held) The metrics of the rows since the last change (None before one).

        Computed by handeye_core.metrics from the ring buffer's rows after the change, so it
        covers at most the buffer's last ``capacity`` frames.
        """
        if not self.changes:
            return None
        now = self._clock()
        key = (self.generation, len(self.changes))
        cached = self._since_cache
        if cached is not None and cached[0] == key and now - cached[1] < _SINCE_PERIOD_S:
            return cached[2]  # recomputed a few times a second, not at every scene frame
        t0 = self.changes[-1].t_s
        rows = self.buffer.latest()
        rows = rows[rows[:, 0] >= t0 - 1e-12]
        if len(rows) == 0:
            return None
        m = compute_metrics(Trace(rows), self.preset.metrics, self.sim.status, self.sim.event_t,
                            scenario=self.preset.scenario)
        out = LiveSummary(float(rows[-1, 0]), len(rows), m.catch_up_s, m.steady_rms_px,
                          m.steady_max_px, m.final_error_px, m.effort_rms_mm_s,
                          m.effort_max_mm_s, m.chatter_mm_s2)
        self._since_cache = (key, now, out)
        return out


    def _reference_view(self, rows: np.ndarray, frames: int, max_rows: int
                        ) -> ReferenceView | None:
        """(state lock held) The pinned reference as it is drawn now."""
        pin = self.pinned
        if pin is None:
            return None
        if self.ref is not None:
            r = self.ref
            return ReferenceView(pin.t_s, True, r.status, self.ref_buffer.latest(frames, max_rows),
                                 self.ref_history.rows(), r.summary(),
                                 pin.changes, r.preset)
        # Not re-run yet: its recorded rows over the live window (it is the live run's past).
        h = pin.history
        lo = rows[0, 0] if len(rows) else 0.0
        end = pin.snapshots[-1][1] if pin.snapshots else pin.start
        return ReferenceView(pin.t_s, False, "pinned", h[h[:, 0] >= lo - 1e-9], h, pin.metrics,
                             pin.changes, end)

    # -- the simulation thread --------------------------------------------------------------------
    def start(self) -> None:
        """Start the background thread (idempotent)."""
        if self._thread is not None:
            return
        self._stop.clear()
        self._thread = threading.Thread(target=self._loop, name="handeye-sim", daemon=True)
        self._thread.start()

    def stop(self, timeout: float = 2.0) -> None:
        """Stop the background thread and wait for it."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)
            self._thread = None

    def _loop(self) -> None:
        last = self._clock()
        while not self._stop.wait(self.tick_s):
            now = self._clock()
            self.tick(now - last)
            last = now

    def tick(self, wall_s: float) -> int:
        """Apply pending commands, then step the frames owed for ``wall_s`` seconds of wall time.

        Returns the number of frames stepped. Called by the thread; tests call it directly.
        """
        try:
            return self._tick(wall_s)
        except Exception as exc:  # surfaced to the user: a frozen dashboard would hide it
            log.exception("simulation thread error")
            with self._ctl:
                self._playing = False
                text = "".join(traceback.format_exception_only(type(exc), exc)).strip()
                self.error = text
                self._events.append(Event("error", f"Simulation error: {text}"))
            return 0

    def _tick(self, wall_s: float) -> int:
        with self._ctl:
            pending, self._pending = self._pending, None
            want_reset, self._want_reset = self._want_reset, False
            want_steps, self._want_steps = self._want_steps, 0
            playing, speed = self._playing, self._speed
            ghost_pending, self._ghost_pending = self._ghost_pending, None
            session_pending, self._session_pending = self._session_pending, None
            pin_pending, self._pin_pending = self._pin_pending, None
        with self._state:
            if session_pending is not None:
                self._start_session(*session_pending)
            if pin_pending == "pin" or (pin_pending == "pin-if-none" and self.pinned is None):
                self._pin()
            elif pin_pending == "unpin":
                self._unpin()
            if ghost_pending is not None:
                self._set_ghost(ghost_pending[0])
            note = ""
            if pending is not None:
                preset, reset, note = pending
                old, self.preset = self.preset, preset
                if reset:
                    want_reset = True
                else:
                    self.sim.set_params(preset)
                    if self.ghost is not None:
                        self.ghost.set_params(ghost_preset(preset, self.ghost_controller))
                    self._record("set", preset=preset)
            if want_reset:
                self._restart(note or ("comparison run changed" if ghost_pending else "Reset"))
            if self._schedule and self._schedule[0].step <= self.session.steps:
                self._apply_scheduled()  # e.g. the Reset a played-back session did after an end
                playing, speed = self._playing, self._speed
            sim = self.sim
            if playing and sim.status in (FINISHED, REACHED):
                self._restart("Play after the end")  # Play on an ended run plays it again
            self._record_pace(playing, speed)
        stepped = 0
        if want_steps:
            stepped += self._step_frames(want_steps, time_limited=False)
        if playing and self.sim.status == RUNNING:
            self._owed_s += min(max(wall_s, 0.0), _MAX_WALL_S) * speed
            frame_dt = self.sim.frame_dt
            n = int(self._owed_s / frame_dt + 1e-9)
            if n:
                done = self._step_frames(n, time_limited=True)
                stepped += done
                self._owed_s -= done * frame_dt
                self._lagging = done < n
                if self._lagging:  # keep a short backlog (rides out a stall), never a long one
                    self._owed_s = min(self._owed_s, speed * _MAX_WALL_S)
        else:
            self._owed_s = 0.0
        self._mark_rate(playing)
        self._announce()
        return stepped

    def _pin(self) -> None:
        """(state lock held) Keep the current run as the reference (see :class:`Pinned`)."""
        summary = self.sim.summary()
        rec = self.session
        self.pinned = Pinned(rec.run_start, tuple(rec.run_snapshots), tuple(rec.run_changes),
                             self.history.rows(), summary, summary.t_s, not rec.run_overflow)
        self.ref = None  # re-run from the next restart on

    def _unpin(self) -> None:
        self.pinned = None
        self.ref = None

    def _set_ghost(self, choice: tuple[ControllerParams, str] | None) -> None:
        """(state lock held) Add, replace or remove the comparison run (a reset follows)."""
        if choice is None:
            self.ghost, self.ghost_controller, self.ghost_name = None, None, ""
        else:
            self.ghost_controller, self.ghost_name = choice
            self.ghost = Simulation(ghost_preset(self.preset, choice[0]), record=False)

    # -- the session record (state lock held) ------------------------------------------------------
    def _record(self, kind: str, preset: Preset | None = None, value: float | None = None,
                note: str = "") -> None:
        self.session.record(kind, self.sim.frame, self.sim.t, preset, value, note)

    def _record_pace(self, playing: bool, speed: float) -> None:
        was_playing, was_speed = self._rec_pace
        if speed != was_speed:
            self._record("speed", value=speed)
        if playing != was_playing:
            self._record("play" if playing else "pause")
        self._rec_pace = (playing, speed)

    def _start_session(self, session: Session | None, preset: Preset | None = None) -> None:
        """Begin a new record at a fresh run (of ``preset``, when given: a Load); with
        ``session``, play it back from its start."""
        self._schedule.clear()
        if preset is not None:
            self.preset = preset
        if session is not None:
            self.preset = session.start
            self._schedule.extend(session.changes)
            # End where the recording ended, so the user sees the state it was downloaded in.
            self._schedule.append(Change(session.steps, 0, 0, 0.0, "pause",
                                         note="end of the played-back session"))
        self._restart(None)
        name = session.name if session is not None else self._session_name
        self.session = SessionRecorder(self.preset, name)
        self._rec_pace = (False, self._speed)

    def _apply_scheduled(self) -> None:
        """Apply the played-back session's changes due before the next step."""
        rec = self.session
        while self._schedule and self._schedule[0].step <= rec.steps:
            change = self._schedule.popleft()
            if change.kind in ("play", "pause", "speed"):
                with self._ctl:
                    if change.kind == "speed" and change.value is not None:
                        self._speed = min(MAX_SPEED, max(MIN_SPEED, change.value))
                    else:
                        self._playing = change.kind == "play"
                continue
            frame, t = self.sim.frame, self.sim.t  # where it applies (a reset zeroes them)
            preset = apply_change(self.sim, self.preset, change)
            self.preset = preset
            if change.kind == "reset":
                self.session.record("reset", frame, t, preset, note=change.note or "Reset")
                self._restart(None, already_reset=True)
            else:
                if self.ghost is not None:
                    self.ghost.set_params(ghost_preset(preset, self.ghost_controller))
                self._record("set", preset=preset)

    @property
    def playing_back(self) -> bool:
        """A session is being played back (changes are still due)."""
        return bool(self._schedule)

    def _restart(self, note: str | None = "Reset", already_reset: bool = False) -> None:
        """(state lock held) New run with the current preset (and the comparison run).

        ``note`` names the restart in the session record (None: not recorded here).
        """
        if note is not None:
            self._record("reset", preset=self.preset, note=note)
        if not already_reset:
            self.sim.reset(self.preset)
        self.buffer.clear()
        if self.ghost is not None:
            self.ghost.reset(ghost_preset(self.preset, self.ghost_controller))
        self.ghost_buffer.clear()
        self.ghost_history.clear()
        self.history.clear()
        pin = self.pinned
        self.ref = None
        if pin is not None and pin.replayable:
            self.ref = Simulation(pin.start, record=False)
            self._ref_next = 0
        self.ref_buffer.clear()
        self.ref_history.clear()
        self.generation += 1
        with self._ctl:  # error belongs to the mailbox lock, like the thread's error report
            self.error = ""
        self._owed_s = 0.0
        self._rate_marks.clear()
        self._announced = RUNNING

    def _step_frames(self, n: int, time_limited: bool) -> int:
        """Advance up to n frames by chunks of _CHUNK, releasing the state lock between chunks."""
        done = 0
        start = self._clock()
        while done < n:
            with self._state:
                if self._schedule and self._schedule[0].step <= self.session.steps:
                    self._apply_scheduled()  # a played-back change due before this frame
                    if time_limited and not self._playing:
                        break
                sim = self.sim
                if sim.status != RUNNING:
                    break
                chunk = min(_CHUNK, n - done)
                if self._schedule:  # stop at the frame the next played-back change is due
                    chunk = min(chunk, max(self._schedule[0].step - self.session.steps, 1))
                rows = sim.advance(chunk)
                self.session.add_rows(rows)
                self.buffer.extend(rows)
                self.history.extend(rows)
                if self.ghost is not None:  # lockstep: as many ghost frames as live ones
                    grows = self.ghost.advance(len(rows))
                    self.ghost_buffer.extend(grows)
                    self.ghost_history.extend(grows)
                if self.ref is not None:  # the pinned run again, its changes at their frames
                    self._advance_reference(len(rows))
                done += len(rows)
                if not len(rows) or sim.status != RUNNING:
                    break
            if time_limited and self._clock() - start > _MAX_BUSY_S:
                break
        return done

    def _advance_reference(self, n: int) -> None:
        """(state lock held) Advance the pinned run's re-run by n frames, applying each of its
        changes right before the frame it was applied at."""
        ref, snaps = self.ref, self.pinned.snapshots if self.pinned is not None else ()
        left = n
        while left > 0 and ref.status == RUNNING:
            while self._ref_next < len(snaps) and snaps[self._ref_next][0] <= ref.frame:
                ref.set_params(snaps[self._ref_next][1])
                self._ref_next += 1
            k = left
            if self._ref_next < len(snaps):
                k = min(k, snaps[self._ref_next][0] - ref.frame)
            rows = ref.advance(k)
            if not len(rows):
                break
            self.ref_buffer.extend(rows)
            self.ref_history.extend(rows)
            left -= len(rows)

    def _mark_rate(self, playing: bool) -> None:
        now = self._clock()
        marks = self._rate_marks
        if not playing:
            marks.clear()
            return
        marks.append((now, self.sim.t))
        while len(marks) > 2 and now - marks[0][0] > 2.0:
            marks.popleft()

    def _announce(self) -> None:
        """Pause and post an event the first time a run diverges or ends."""
        sim = self.sim
        if sim.status == self._announced:
            return
        self._announced = sim.status
        with self._ctl:
            self._playing = False
            if sim.status == DIVERGED:
                msg = f"Diverged at t = {sim.event_t:.3f} s: {sim.reason}. Press Reset."
            elif sim.status == REACHED:
                msg = f"Target reached at t = {sim.event_t:.3f} s."
            else:
                msg = f"Run finished at t = {sim.t:.1f} s."
            self._events.append(Event(sim.status, msg))
