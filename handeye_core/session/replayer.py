"""Replay: a session re-run headless, each change applied before the step it was recorded at,
through the one :func:`apply_change` that live playback uses too."""

from __future__ import annotations

import hashlib
import os
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..errors import Problem, SessionError
from ..files import atomic_writer
from ..params import Preset
from ..presets import preset_from_dict, to_dict
from ..sim import Simulation
from ..trace import COLUMNS
from .model import DEFAULT_MAX_STEPS, Change, Session


def apply_change(sim: Simulation, preset: Preset, change: Change) -> Preset:
    """Apply one change to ``sim`` (whose parameters are ``preset``); returns the new preset.

    The one implementation used by headless replay and live playback. Pacing changes (play,
    pause, speed) return ``preset`` unchanged: they do not touch the simulation.
    """
    if change.kind == "set":
        new = change.preset or preset_from_dict(to_dict(preset), "session", change.updates)
        sim.set_params(new)
        return new
    if change.kind == "reset":
        new = change.preset or preset
        if change.updates:
            new = preset_from_dict(to_dict(new), "session", change.updates)
        sim.reset(new)
        return new
    return preset


@dataclass(frozen=True)
class ReplayResult:
    """The rows of a replayed session and what they prove."""

    rows: np.ndarray  # (steps, len(COLUMNS)): every row stepped, across restarts
    run: np.ndarray  # (steps,) int: which run (restarts before the row) each row belongs to
    digest: str
    matches: bool | None  # digest equals the recorded one (None: the session has no digest)
    final_preset: Preset
    status: str  # the simulation's status after the last step


def replay(session: Session, max_steps: int | None = DEFAULT_MAX_STEPS,
           on_change: Callable[[Change], None] | None = None) -> ReplayResult:
    """Re-run ``session`` headless: each change applies before the step it was recorded at.

    Refuses (SessionError) a session longer than ``max_steps`` rows (None: no limit), and one
    whose run ended at a step where the recording stepped on (not a session of this model).
    """
    n = session.steps
    if max_steps is not None and n > max_steps:
        raise SessionError([Problem(
            "session", f"of {n} steps", f"longer than the limit of {max_steps} steps "
            f"({n * len(COLUMNS) * 8 / 1e6:.0f} MB of rows)", allow="--max-steps", need=str(n))])
    need = n * (len(COLUMNS) + 1) * 8  # the rows and their run numbers, bytes
    have = _physical_memory()
    if have and need > have:
        raise SessionError([f"session of {n} steps needs {need / 1e9:.3g} GB for its rows; this "
                            f"machine has {have / 1e9:.3g} GB"])
    sim = Simulation(session.start, record=False)
    preset = session.start
    try:
        rows = np.empty((n, len(COLUMNS)))
        runs = np.empty(n, dtype=np.int64)
    except MemoryError:
        raise SessionError([f"session of {n} steps: cannot allocate {need / 1e9:.3g} GB for its "
                            "rows"]) from None
    changes, ci, run = session.changes, 0, 0
    k = 0
    while k < n:
        while ci < len(changes) and changes[ci].step == k:
            preset, run = _apply(sim, preset, changes[ci], run, on_change)
            ci += 1
        upto = changes[ci].step if ci < len(changes) and changes[ci].step < n else n
        block = sim.advance(upto - k)  # the frames up to the next change, in one go
        if len(block) < upto - k:
            stop = k + len(block)
            raise SessionError([f"the run {sim.status} at step {stop} (t = {sim.t:.3f} s) but "
                                f"the session steps on to {n} without a Reset: it was recorded "
                                "with another model version"])
        rows[k:upto] = block
        runs[k:upto] = run
        k = upto
    while ci < len(changes):  # changes after the last row (e.g. a final pause)
        preset, run = _apply(sim, preset, changes[ci], run, on_change)
        ci += 1
    digest = "sha256:" + hashlib.sha256(rows.tobytes()).hexdigest()
    matches = None if not session.digest else digest == session.digest
    return ReplayResult(rows, runs, digest, matches, preset, sim.status)


def _physical_memory() -> int:
    """Bytes of RAM of this machine (0 when the system does not say)."""
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        return 0


def _apply(sim: Simulation, preset: Preset, change: Change, run: int,
           on_change: Callable[[Change], None] | None) -> tuple[Preset, int]:
    preset = apply_change(sim, preset, change)
    if change.kind == "reset":
        run += 1
    if on_change is not None:
        on_change(change)
    return preset, run


def save_replay(result: ReplayResult, path: str) -> None:
    """Write a replayed trace as .npz: one array per column of COLUMNS, plus ``run``."""
    with atomic_writer(path, binary=True) as handle:  # the old file or the whole new one
        np.savez_compressed(handle, **{name: result.rows[:, i] for i, name in enumerate(COLUMNS)},
                            run=result.run)
