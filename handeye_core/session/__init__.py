"""Tuning sessions: a start preset and the timed live changes of a run, replayable bit for bit.

A session is what a user did in the dashboard, as data: the preset the run started from and every
change the running simulation *applied*, each at the step (frame boundary) where it applied. The
dashboard's runner records every change it applies once, into a :class:`SessionRecorder`: the one
record of applied changes. The session file is derived from it, and so are the current run's
parameter changes (:attr:`SessionRecorder.run_changes`, one :class:`AppliedChange` per key: the
chart markers and the "since the last change" metrics) and the presets a pinned run is re-run
with (:attr:`SessionRecorder.run_snapshots`). ``replay`` re-runs a :class:`Session`
headless and applies each change before stepping the same frame, through the one function
:func:`apply_change` (which calls ``Simulation.set_params`` or ``Simulation.reset``). The live run
and its replay therefore produce the same rows, every column, bit for bit; the recorder keeps a
SHA-256 digest of every row it saw, so a replay can prove it.

Kinds of change (one :class:`Change` each):

- ``set``: dotted keys with their new values (``controller.x.k0 = 80.0``), applied between two
  steps; the run continues from its state (gains, noise level, camera pose, ...).
- ``reset``: the run restarts at t = 0, optionally with a whole new preset (Load, upload) or new
  keys; also recorded when Play restarts an ended run and when a comparison run is chosen.
- ``play``, ``pause``, ``speed``: the pacing of the live run. The trace is counted in steps, so
  these never change it; a live playback of a session honours them.

File format (TOML, see docs/reports-and-sessions.md, "Tuning sessions that replay exactly"): a
``[session]`` table (format, version, steps, digest, ...), the ``[start]`` preset and an array
``[[change]]`` with ``step``, ``run``, ``frame``, ``t_s``, ``kind`` and, by kind, ``set`` (a table of dotted keys), ``preset`` (a whole preset table),
``value`` (speed) and ``note``. Bounded: at most MAX_CHANGES changes; past that the recorder stops
and the session ends at the step of the first change it could not keep (``truncated = true``), so
what it holds still replays exactly. Files over MAX_SESSION_BYTES are refused.

The package is split by job: ``model`` (the data), ``diffs`` (preset differences), ``recorder``
(the live record), ``fileformat`` (the TOML file) and ``replayer`` (headless replay and the one
``apply_change``). Everything public is re-exported here.
"""

from __future__ import annotations

from ..errors import SessionError
from .diffs import flatten, preset_changes, preset_diff, share_unchanged
from .fileformat import dumps, load, loads, read_session_bytes
from .model import (DEFAULT_MAX_STEPS, KINDS, MAX_CHANGES, MAX_RUN_CHANGES, MAX_SESSION_BYTES,
                    MAX_SESSION_NESTING, NOT_RUN_KEYS, SESSION_FORMAT, SESSION_VERSION, AppliedChange, Change, Session)
from .recorder import SessionRecorder
from .replayer import ReplayResult, apply_change, replay, save_replay

__all__ = [
    "DEFAULT_MAX_STEPS", "KINDS", "MAX_CHANGES", "MAX_RUN_CHANGES", "MAX_SESSION_BYTES",
    "NOT_RUN_KEYS", "SESSION_FORMAT", "SESSION_VERSION", "AppliedChange", "Change",
    "ReplayResult", "Session", "SessionError", "SessionRecorder", "apply_change", "dumps",
    "flatten", "load", "loads", "MAX_SESSION_NESTING", "preset_changes", "read_session_bytes", "preset_diff", "replay", "save_replay",
    "share_unchanged",
]
