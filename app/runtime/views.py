"""What the runner hands to drawing code: frozen copies taken under the runner's lock.

A view is never mutated and shares no array with the simulation thread, so the render thread and
GUI callbacks may keep and read one for as long as they like.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from handeye_core.live_metrics import LiveSummary
from handeye_core.params import Preset
from handeye_core.session import AppliedChange
from handeye_core.sim import RUNNING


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


@dataclass(frozen=True)
class ComparedView:
    """A copy of the compared run (same shape as the live part of RunView)."""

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
class SessionInfo:
    """The session record as the session panel shows it (counted under the runner's lock)."""

    name: str
    changes: int  # changes recorded
    max_changes: int  # the record's cap
    steps: int  # rows recorded
    truncated: bool  # the cap was hit: the record ended
    playing_back: bool  # an uploaded session's changes are still due
    playback: int  # the latest played-back session's number (0: none yet); see Playback.number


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
    rows: np.ndarray  # recent trace rows (decimated): trace.COLUMNS, + lost in image mode
    metrics: LiveSummary
    q: np.ndarray | None  # arm joint angles (arm kinematics), rad
    error: str  # the last exception of the simulation thread, "" if none
    generation: int  # increments at every reset
    compared: ComparedView | None = None  # the compared run, if one is chosen
    event_t: float | None = None  # time of reach or divergence (Simulation.event_t), s
    history: np.ndarray | None = None  # the whole run so far (DecimatedHistory rows)
    changes: tuple[AppliedChange, ...] = ()  # the live changes of this run, oldest first
    since: LiveSummary | None = None  # metrics since the last change (None: no change yet)
    reference: ReferenceView | None = None  # the pinned reference, if one is pinned
    session: SessionInfo | None = None  # the session record, as counted now
    camera_frame: np.ndarray | None = None  # image mode: the last rendered 8-bit frame
    detection_px: tuple[float, float] | None = None  # image mode: the detection in it

    @property
    def state(self) -> str:
        """What the run is doing, one word (see :func:`run_state`)."""
        return run_state(self.status, self.playing, self.error)



@dataclass(frozen=True)
class Event:
    """Something the user should be told: kind is diverged, lost, finished, reached, error or info."""

    kind: str
    message: str
