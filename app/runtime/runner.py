"""The simulation thread of the dashboard: its tracks stepped in lockstep in real time.

A :class:`~app.runtime.track.Track` is one Simulation with its ring buffer and whole-run history:
the live run, and when asked the compared run and the pinned run's re-run. Callers (GUI
callbacks, any thread) never touch a track: they publish an immutable Preset or a command into
the :class:`~app.runtime.mailbox.Mailbox`, taken by the simulation thread between two steps, so
a gain change applies at the next step (see docs/architecture-threads.md).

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

An optional compared run steps in lockstep: a second track of the live preset with
only its ``controller`` section taken from a comparison preset (:func:`compared_preset`), stepped in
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
import threading
import time
import traceback
from collections.abc import Callable

import numpy as np

from handeye_core.metrics import RunningMetrics
from handeye_core.params import ControllerParams, Preset
from handeye_core.session import (AppliedChange, Session,  # noqa: F401
                                  SessionRecorder, apply_change, preset_changes, share_unchanged)
from handeye_core.sim import DIVERGED, FINISHED, LOST, REACHED, RUNNING, Simulation

# Re-exported: the runner's public vocabulary, importable from here as before the split.
from app.runtime.commands import RunnerCommands
from app.runtime.reading import RunnerReading
from app.runtime.session_keeping import SessionKeeping
from app.runtime.buffers import HISTORY_ROWS, DecimatedHistory, RingBuffer  # noqa: F401
from app.runtime.mailbox import MAX_SPEED, MIN_SPEED, Commands, Mailbox, Pin  # noqa: F401
from app.runtime.playback import Pace, Playback
from app.runtime.prepare import prepare_key
from app.runtime.track import (ComparedTrack, ReplayTrack, Track, compared_preset,  # noqa: F401
                               recorded_reference)
from app.runtime.views import (ComparedView, Event, Pinned, ReferenceView, RunView,  # noqa: F401
                               SessionInfo, run_state)

log = logging.getLogger(__name__)

SPEEDS: tuple[float, ...] = (0.25, 0.5, 1.0, 2.0, 5.0, 10.0, 20.0)
_MAX_WALL_S = 0.25  # a tick never owes more than this much wall time (after a stall, don't race)
_MAX_BUSY_S = 0.03  # stepping stops after this much CPU per tick so commands stay responsive
_CHUNK = 256  # frames stepped between two looks at the clock and two releases of the state lock
#: A run whose compiled kernel has not come this long after it began to wait for it (a compile
#: takes under a minute; the preparation may have failed) stops with an error instead of
#: waiting for ever: the page says why, and Reset or Load go through again.
WAIT_LIMIT_S = 180.0


class Runner(RunnerCommands, RunnerReading, SessionKeeping):
    """Owns the tracks (live, compared, pinned re-run); steps them in a background thread (or by
    explicit ticks in tests).

    Ownership: any thread may call the command methods (they only write the :class:`Mailbox`),
    :meth:`view`, :meth:`session_snapshot` and :meth:`pop_events` (copies taken under a lock).
    Everything else, the tracks, the session recorder, the playback queue and the pacing, is the
    simulation thread's, changed only under ``_state``; the attributes below that expose them
    (``sim``, ``buffer``, ``ref``, ``session``, ``changes``) are for tests that drive the runner
    by :meth:`tick` from one thread.
    """

    def __init__(self, preset: Preset, *, capacity: int = 1 << 15, tick_s: float = 0.005,
                 clock: Callable[[], float] = time.monotonic, name: str = "",
                 prepare: Callable[[Preset], None] | None = None):
        self.tick_s = tick_s
        self._prepare = prepare  # the tracks' kernels, prepared in the background (track.Track)
        self._clock = clock
        self._capacity = capacity
        # Lock order, where both are held: _state, then the mailbox's.
        self._mail = Mailbox(name)  # any thread
        self._state = threading.Lock()  # guards everything below
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self.preset = preset
        self.live = Track(preset, capacity, prepare)
        self.compared: ComparedTrack | None = None
        self.pinned: Pinned | None = None
        self.replay: ReplayTrack | None = None  # the pinned run's re-run (after a restart)
        self.generation = 0
        self._pace = Pace()
        self._announced = RUNNING
        # "since the last change": running sums over every row after it (not the ring buffer,
        # which after a wrap would cover only its last rows); keyed by (generation, change).
        self._since_sums: RunningMetrics | None = None
        self._since_key: tuple | None = None
        # The one record of applied changes: the session file, this run's changes (markers,
        # "since") and a pinned run's re-run all come from it.
        self.session = SessionRecorder(preset, name)
        self._rec_pace = (False, 1.0)  # play state and speed as last recorded
        self._playback = Playback()  # a session being played back
        # Frames a track still owes to be in lockstep with the live run: it waits for its
        # compiled kernel (Simulation.waiting), which the preparation loads in its own thread.
        self._behind: dict[Track, int] = {}
        self._waiting_since: float | None = None  # when a track began to wait (this clock)
        # prepare_key -> why its preparation failed (told by the preparation's thread)
        self._prep_failed: dict[tuple, str] = {}

    # -- the tracks, for single-threaded tests ----------------------------------------------------
    @property
    def sim(self) -> Simulation:
        return self.live.sim

    @property
    def buffer(self) -> RingBuffer:
        return self.live.buffer

    @property
    def history(self) -> DecimatedHistory:
        return self.live.history

    @property
    def ref(self) -> Simulation | None:
        return self.replay.sim if self.replay is not None else None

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
    def playing_back(self) -> bool:
        """A session is being played back (changes are still due)."""
        with self._state:
            return self._playback.active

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
            text = "".join(traceback.format_exception_only(type(exc), exc)).strip()
            self._mail.stop(Event("error", f"Simulation error: {text}"), error=text)
            return 0

    def _tick(self, wall_s: float) -> int:
        with self._state:
            caught_up = self._catch_up()
            if self._waited_too_long(caught_up):
                caught_up = True
        if not caught_up:  # commands wait too: an edit applies to every track at one frame
            self._pace.owed_s = 0.0
            return 0
        cmd = self._mail.take()
        with self._state:
            playing, speed = self._apply(cmd)
        stepped = 0
        if cmd.steps:
            stepped += self._step_frames(cmd.steps, time_limited=False)
        sim = self.live.sim  # only this thread changes it: safe to read between chunks
        pace, lagging = self._pace, None  # owed_s is this thread's alone; lagging is shown
        if playing and sim.status == RUNNING:
            pace.owed_s += min(max(wall_s, 0.0), _MAX_WALL_S) * speed
            frame_dt = sim.frame_dt
            n = int(pace.owed_s / frame_dt + 1e-9)
            if n:
                done = self._step_frames(n, time_limited=True)
                stepped += done
                pace.owed_s -= done * frame_dt
                lagging = done < n
                if lagging:  # keep a short backlog (rides out a stall), never a long one
                    pace.owed_s = min(pace.owed_s, speed * _MAX_WALL_S)
        else:
            pace.owed_s = 0.0
        with self._state:  # what view() reads is written under the lock it reads under
            if lagging is not None:
                pace.lagging = lagging
            pace.mark(self._clock(), sim.t, playing)
            self._announce()
        return stepped

    def _apply(self, cmd: Commands) -> tuple[bool, float]:
        """(state lock held) Apply the commands taken at this frame boundary; (playing, speed)."""
        playing, speed = cmd.playing, cmd.speed
        if cmd.session is not None:
            loaded = cmd.session[1] if len(cmd.session) > 1 else None
            self._start_session(cmd.session[0], cmd.session_name, speed, loaded)
        if cmd.pin is Pin.PIN or (cmd.pin is Pin.PIN_IF_NONE and self.pinned is None):
            self._pin()
        elif cmd.pin is Pin.UNPIN:
            self.pinned, self.replay = None, None
        if cmd.compared is not None:
            self._set_compared(cmd.compared[0])
        want_reset, note = cmd.reset, ""
        if cmd.preset is not None:
            preset, reset, note = cmd.preset
            self.preset = preset
            if reset:
                want_reset = True
            else:
                self.live.sim.set_params(preset)
                if self.compared is not None:
                    self.compared.follow(preset)
                self._record("set", preset=preset)
        if want_reset:
            self._restart(note or ("compared run changed" if cmd.compared else "Reset"))
        if self._playback.due(self.session.steps):
            self._apply_scheduled()  # e.g. the Reset a played-back session did after an end
            playing, speed = self._mail.pace()
        if playing and self.live.sim.status in (FINISHED, REACHED):
            self._restart("Play after the end")  # Play on an ended run plays it again
        self._record_pace(playing, speed)
        return playing, speed

    def _pin(self) -> None:
        """(state lock held) Keep the current run as the reference (see :class:`Pinned`)."""
        summary = self.live.sim.summary()
        rec = self.session
        self.pinned = Pinned(rec.run_start, tuple(rec.run_snapshots), tuple(rec.run_changes),
                             self.live.history.rows(), summary, summary.t_s, not rec.run_overflow)
        self.replay = None  # re-run from the next restart on

    def _set_compared(self, choice: tuple[ControllerParams, str] | None) -> None:
        """(state lock held) Add, replace or remove the compared run (a reset follows)."""
        self.compared = (None if choice is None
                         else ComparedTrack(self.preset, choice[0], choice[1], self._capacity,
                                            self._prepare))

    def _restart(self, note: str | None = "Reset", already_reset: bool = False) -> None:
        """(state lock held) Every track back to t = 0 with the current preset.

        ``note`` names the restart in the session record (None: not recorded here).
        """
        if note is not None:
            self._record("reset", preset=self.preset, note=note)
        self.live.reset(None if already_reset else self.preset)
        if self.compared is not None:
            self.compared.restart(self.preset)
        pin = self.pinned
        self.replay = (ReplayTrack(pin, self._capacity, self._prepare)
                       if pin is not None and pin.replayable else None)
        self._behind.clear()  # every track starts again together
        self._waiting_since = None
        self.generation += 1
        self._mail.clear_error()
        self._pace.clear()
        self._announced = RUNNING

    def _step_frames(self, n: int, time_limited: bool) -> int:
        """Advance every track up to n frames by chunks of _CHUNK, releasing the state lock
        between chunks."""
        done = 0
        start = self._clock()
        while done < n:
            with self._state:
                if self._playback.due(self.session.steps):
                    self._apply_scheduled()  # a played-back change due before this frame
                    if time_limited and not self._mail.pace()[0]:
                        break
                if self.live.sim.status != RUNNING:
                    break
                chunk = self._playback.frames_to_next(self.session.steps, min(_CHUNK, n - done))
                rows = self.live.advance(chunk)
                self.session.add_rows(rows)
                self._feed_since(rows)
                for other in (self.compared, self.replay):  # lockstep: as many frames as live
                    if other is not None:
                        self._lockstep(other, len(rows))
                done += len(rows)
                if not len(rows) or self.live.sim.status != RUNNING or self._behind:
                    break
            if time_limited and self._clock() - start > _MAX_BUSY_S:
                break
        return done

    def _lockstep(self, track: Track, frames: int) -> None:
        """(state lock held) Advance ``track`` by ``frames``; what it could not step while it
        waits for its compiled kernel it owes (:meth:`_catch_up`)."""
        owed = frames - len(track.advance(frames))
        if owed > 0 and track.sim.status == RUNNING and track.sim.waiting:
            self._behind[track] = owed

    def preparation_failed(self, preset: Preset, reason: str) -> None:
        """The compiled simulation of ``preset`` could not be prepared (any thread: the
        preparation's listener): a track waiting for it stops at its next tick with ``reason``."""
        with self._state:
            self._prep_failed[prepare_key(preset)] = reason

    def _failure_waited_for(self) -> str | None:
        """(state lock held) Why the preparation of a kernel a track waits for failed, if it
        did."""
        if not self._prep_failed:
            return None
        for track in (self.live, self.compared, self.replay):
            if track is not None and track.sim.waiting:
                reason = self._prep_failed.get(prepare_key(track.sim.preset))
                if reason is not None:
                    return reason
        return None

    def _waited_too_long(self, caught_up: bool) -> bool:
        """(state lock held) True when a track waits for a compiled kernel whose preparation
        failed (told by :meth:`preparation_failed`), or has waited WAIT_LIMIT_S for it: the run
        is then stopped with the reason, and the tracks stop owing frames."""
        if caught_up and not (self.live.sim.waiting and self._mail.pace()[0]):  # not playing
            self._waiting_since = None
            return False
        failed = self._failure_waited_for()
        now = self._clock()
        if failed is None:
            if self._waiting_since is None:
                self._waiting_since = now
                return False
            if now - self._waiting_since < WAIT_LIMIT_S:
                return False
        self._waiting_since = None
        self._behind.clear()
        if failed is not None:
            text = (f"the run needs the compiled simulation from t = {self.live.sim.t:.3f} s "
                    f"on, and preparing it failed ({failed}); Reset, or choose another law")
        else:
            text = (f"the run needs the compiled simulation from t = {self.live.sim.t:.3f} s "
                    f"on (its arithmetic leaves the finite numbers there, or its MuJoCo loop "
                    f"needs it) and it has not come in {WAIT_LIMIT_S:g} s; see the "
                    f"preparation line, then Reset")
        self._mail.stop(Event("error", f"Simulation error: {text}"), error=text)
        return True

    def _catch_up(self) -> bool:
        """(state lock held) Step the tracks that owe frames; True once none owes any."""
        for track, owed in list(self._behind.items()):
            del self._behind[track]
            if track in (self.compared, self.replay):  # not replaced since
                self._lockstep(track, owed)
        return not self._behind

    def _announce(self) -> None:
        """(state lock held) Pause and post an event the first time a run diverges or ends."""
        sim = self.live.sim
        if sim.status == self._announced:
            return
        self._announced = sim.status
        if sim.status == DIVERGED:
            msg = f"Diverged at t = {sim.event_t:.3f} s: {sim.reason}. Press Reset."
        elif sim.status == LOST:
            msg = f"Marker lost at t = {sim.event_t:.3f} s: {sim.reason}. Press Reset."
        elif sim.status == REACHED:
            msg = f"Target reached at t = {sim.event_t:.3f} s."
        else:
            msg = f"Run finished at t = {sim.t:.1f} s."
        self._mail.stop(Event(sim.status, msg))
