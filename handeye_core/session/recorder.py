"""The one record of the changes a live run applies (:class:`SessionRecorder`), bounded."""

from __future__ import annotations

import hashlib
from collections.abc import Mapping
from typing import Any

import numpy as np

from ..params import Preset
from .diffs import preset_changes, preset_diff, share_unchanged
from .model import (KINDS, MAX_CHANGES, MAX_RUN_CHANGES, NOT_RUN_KEYS, AppliedChange, Change,
                    Session)


class SessionRecorder:
    """The one record of the changes a live run applies, and a digest of its rows (bounded).

    The runner calls :meth:`record` for every change it applies (at a frame boundary, before the
    next step) and :meth:`add_rows` with every block of rows it stepped, in order. From it come
    the session (:meth:`session`, its file) and the current run's views: ``run_start`` (the preset
    at its last restart), ``run_changes`` (its parameter changes, key by key, oldest first: the
    chart markers and the "since" metrics), ``run_snapshots`` ((frame, preset from then on) per
    change frame: how a pinned run is re-run) and ``run_overflow`` (more than ``max_run_changes``
    key changes: the run's views stopped growing). The session's own cap (``max_changes``, then
    ``truncated``) does not stop the run's views; a restart clears them.
    """

    def __init__(self, start: Preset, name: str = "", max_changes: int = MAX_CHANGES,
                 max_run_changes: int = MAX_RUN_CHANGES):
        self.start = start
        self.name = name
        self.max_changes = max_changes
        self.max_run_changes = max_run_changes
        self.changes: list[Change] = []
        self.steps = 0
        self.run = 0
        self.truncated = False
        self._hash = hashlib.sha256()
        self._preset = start  # the preset in force, to diff the next change against
        self.keep_rows: list[np.ndarray] | None = None  # set to [] to keep every row (tests)
        self._new_run(start)

    def _new_run(self, preset: Preset) -> None:
        self.run_start = preset
        self.run_changes: list[AppliedChange] = []
        self.run_snapshots: list[tuple[int, Preset]] = []
        self.run_overflow = False

    def _index_run(self, kind: str, frame: int, t_s: float, before: Preset, after: Preset) -> None:
        """Keep the current run's views of a change (also past the session's cap)."""
        if kind == "reset":
            self._new_run(after)
            return
        if kind != "set" or after is before:
            return
        # [meta] (description, provenance) and [expect] (checks of a saved preset) do not reach
        # the simulation: editing them is not a change of the run.
        diffs = [d for d in preset_changes(before, after) if not d[0].startswith(NOT_RUN_KEYS)]
        if not diffs:
            return
        if len(self.run_changes) + len(diffs) > self.max_run_changes:
            self.run_overflow = True
            return
        self.run_changes.extend(AppliedChange(float(t_s), frame, k, a, b) for k, a, b in diffs)
        snap = share_unchanged(after, before)
        if self.run_snapshots and self.run_snapshots[-1][0] == frame:
            self.run_snapshots[-1] = (frame, snap)  # several changes before one frame
        else:
            self.run_snapshots.append((frame, snap))

    def record(self, kind: str, frame: int, t_s: float, preset: Preset | None = None,
               value: float | None = None, note: str = "") -> Change | None:
        """Note a change applied now (before row ``self.steps``); None once the cap was hit.

        ``preset`` is the preset in force after a "set" or "reset" (for a reset, None keeps the
        current one).
        """
        if kind not in KINDS:
            raise ValueError(f"unknown change kind {kind!r}")
        before = self._preset
        after = preset if kind in ("set", "reset") and preset is not None else before
        self._index_run(kind, frame, t_s, before, after)
        if not self.truncated and len(self.changes) >= self.max_changes:
            self.truncated = True  # the session ends here: what it holds still replays exactly
        if self.truncated:
            self._preset = after
            return None
        updates: Mapping[str, Any] = {}
        whole = None
        if kind in ("set", "reset") and preset is not None and preset != self._preset:
            diff = preset_diff(self._preset, preset)
            if diff is None or kind == "reset" and note.startswith("load"):
                whole = preset
            else:
                updates = diff
            self._preset = preset
        if kind == "set" and not updates and whole is None:
            return None  # nothing changed
        change = Change(self.steps, self.run, frame, float(t_s), kind, updates, whole,
                        None if value is None else float(value), note)
        if kind == "reset":
            self.run += 1
        self.changes.append(change)
        return change

    def add_rows(self, rows: np.ndarray) -> None:
        """Count and hash rows just stepped (shape (n, len(COLUMNS)), float64)."""
        if self.truncated or len(rows) == 0:
            return
        block = np.ascontiguousarray(rows, dtype=np.float64)
        self._hash.update(block.tobytes())
        self.steps += len(block)
        if self.keep_rows is not None:
            self.keep_rows.append(block.copy())

    @property
    def digest(self) -> str:
        return "sha256:" + self._hash.hexdigest()

    def session(self) -> Session:
        """A snapshot of what was recorded so far."""
        return Session(self.start, tuple(self.changes), self.steps, self.digest, self.name,
                       self.truncated)
