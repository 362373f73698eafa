"""The runner's mailbox: what any thread may ask of the simulation thread, behind one small lock.

GUI callbacks (from viser's worker pool, concurrently) only ever write here: a new preset, a
command (play, pause, reset, step, speed, pin, compare, session) is one assignment under the
lock. The simulation thread empties it once per tick with :meth:`Mailbox.take`, which hands back
a frozen :class:`Commands`, so what the thread acts on cannot change under it. The play state,
the speed, the thread's error and the event queue live here too (both sides read and write them),
and are read only through the lock.
"""

from __future__ import annotations

import math
import threading
from collections import deque
from dataclasses import dataclass
from enum import StrEnum

from handeye_core.params import ControllerParams, Preset
from handeye_core.session import Session

from app.runtime.views import Event

MIN_SPEED, MAX_SPEED = 0.05, 100.0

#: A requested comparison: (controller, name), or None to stop comparing.
ComparedChoice = tuple[ControllerParams, str] | None


class Pin(StrEnum):
    """What is asked of the pinned reference run."""

    PIN = "pin"  # pin the live run as the reference
    PIN_IF_NONE = "pin-if-none"  # pin it when nothing is pinned yet (Apply and restart)
    UNPIN = "unpin"  # drop the reference


def clamp_speed(speed: float) -> float:
    """Simulated seconds per wall second, clamped to [MIN_SPEED, MAX_SPEED]."""
    if not math.isfinite(speed):
        raise ValueError(f"speed must be finite (got {speed})")
    return min(MAX_SPEED, max(MIN_SPEED, float(speed)))


@dataclass(frozen=True)
class Commands:
    """Everything asked since the last tick, taken at once (see :meth:`Mailbox.take`)."""

    preset: tuple[Preset, bool, str] | None  # (preset, restart with it, note)
    reset: bool
    steps: int
    playing: bool
    speed: float
    # (choice,) when asked, so "remove" differs from "no request"
    compared: tuple[ComparedChoice] | None
    # (session,) to play back, (None,): a new record, (None, preset): a new record of a Load
    session: tuple[Session | None] | tuple[None, Preset] | None
    session_name: str
    pin: Pin | None


class Mailbox:
    """Pending commands, play state, speed, the last error and events, under one lock."""

    def __init__(self, name: str = ""):
        self._lock = threading.Lock()
        self._preset: tuple[Preset, bool, str] | None = None
        self._reset = False
        self._steps = 0
        self._playing = False
        self._speed = 1.0
        self._compared: tuple[ComparedChoice] | None = None
        self._session: tuple[Session | None] | tuple[None, Preset] | None = None
        self._session_name = name
        self._pin: Pin | None = None
        self._error = ""
        self._events: deque[Event] = deque(maxlen=100)

    # -- any thread -------------------------------------------------------------------------------
    def publish(self, preset: Preset, reset: bool, note: str) -> None:
        with self._lock:
            keep = self._preset if self._preset is not None and self._preset[1] else None
            self._preset = (preset, reset or keep is not None, note or (keep[2] if keep else ""))

    def new_session(self, name: str) -> None:
        with self._lock:
            self._session = (None,)
            self._session_name = name

    def load(self, preset: Preset, name: str) -> None:
        with self._lock:
            self._session = (None, preset)
            self._session_name = name
            self._preset = None
            self._reset = False

    def play_session(self, session: Session) -> None:
        with self._lock:
            self._session = (session,)
            self._preset = None
            self._reset = False

    def set_compared(self, choice: ComparedChoice) -> None:
        with self._lock:
            self._compared = (choice,)
            self._reset = True

    def pin(self, how: Pin | str) -> None:
        with self._lock:
            self._pin = Pin(how)  # ValueError for a word that is not a Pin

    def apply_and_restart(self) -> None:
        with self._lock:
            if self._pin != Pin.PIN:
                self._pin = Pin.PIN_IF_NONE
            self._reset = True
            self._playing = True

    def set_playing(self, playing: bool) -> None:
        with self._lock:
            self._playing = playing

    def reset(self) -> None:
        with self._lock:
            self._reset = True

    def step_once(self) -> None:
        with self._lock:
            self._playing = False
            self._steps += 1

    def set_speed(self, speed: float) -> None:
        speed = clamp_speed(speed)
        with self._lock:
            self._speed = speed

    def pace(self) -> tuple[bool, float]:
        """(playing, speed) as they are now."""
        with self._lock:
            return self._playing, self._speed

    def status(self) -> tuple[bool, float, str]:
        """(playing, speed, error) read together."""
        with self._lock:
            return self._playing, self._speed, self._error

    def pop_events(self) -> list[Event]:
        with self._lock:
            out = list(self._events)
            self._events.clear()
            return out

    # -- the simulation thread --------------------------------------------------------------------
    def take(self) -> Commands:
        """Empty the mailbox: the commands asked since the last call, with play state and speed."""
        with self._lock:
            out = Commands(self._preset, self._reset, self._steps, self._playing, self._speed,
                           self._compared, self._session, self._session_name, self._pin)
            self._preset, self._reset, self._steps = None, False, 0
            self._compared, self._session, self._pin = None, None, None
            return out

    def stop(self, event: Event | None = None, error: str | None = None) -> None:
        """Pause, and post ``event`` / keep ``error`` (a diverged or ended run, a failure)."""
        with self._lock:
            self._playing = False
            if error is not None:
                self._error = error
            if event is not None:
                self._events.append(event)

    def clear_error(self) -> None:
        with self._lock:
            self._error = ""
