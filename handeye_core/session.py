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

File format (TOML, see README "Tuning sessions"): a ``[session]`` table (format, version, steps,
digest, ...), the ``[start]`` preset and an array ``[[change]]`` with ``step``, ``run``, ``frame``,
``t_s``, ``kind`` and, by kind, ``set`` (a table of dotted keys), ``preset`` (a whole preset table),
``value`` (speed) and ``note``. Bounded: at most MAX_CHANGES changes; past that the recorder stops
and the session ends at the step of the first change it could not keep (``truncated = true``), so
what it holds still replays exactly. Files over MAX_SESSION_BYTES are refused.
"""

from __future__ import annotations

import hashlib
import tomllib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
import tomli_w
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from .params import Preset
from .presets import PresetError, format_validation_error, preset_from_dict, to_dict
from .sim import Simulation
from .trace import COLUMNS

SESSION_FORMAT = "handeye-session"
SESSION_VERSION = 1
MAX_CHANGES = 2000  # changes kept per session; then the session ends (see module docstring)
MAX_RUN_CHANGES = 10_000  # key changes kept per run for its markers; beyond: not re-runnable
NOT_RUN_KEYS = ("meta.", "expect.")  # preset sections that do not reach the simulation
MAX_SESSION_BYTES = 8 << 20  # a session file larger than this is refused unread
DEFAULT_MAX_STEPS = 2_000_000  # replay refuses longer sessions unless asked (288 MB of rows)
KINDS = ("set", "reset", "play", "pause", "speed")
_EMPTY_DIGEST = "sha256:" + hashlib.sha256(b"").hexdigest()


class SessionError(ValueError):
    """A session that cannot be used; ``problems`` holds one readable line per problem."""

    def __init__(self, problems: list[str]):
        super().__init__("\n".join(problems))
        self.problems = problems


@dataclass(frozen=True)
class Change:
    """One change the running simulation applied, before stepping row ``step`` of the session.

    ``step`` counts rows stepped since the session started (across restarts); ``run`` is the number
    of restarts before it; ``frame`` and ``t_s`` are the frame and simulation time (s) of that run
    at which it applied. ``updates`` maps dotted keys to new values (kind "set", or "reset" with
    new keys); ``preset`` is a whole new preset (a Load or upload); ``value`` the new speed.
    """

    step: int
    run: int
    frame: int
    t_s: float
    kind: str
    updates: Mapping[str, Any] = field(default_factory=dict)
    preset: Preset | None = None
    value: float | None = None
    note: str = ""

    def describe(self) -> str:
        """A short human line: ``t = 2.000 s: controller.x.k0 = 80``."""
        if self.kind == "set":
            what = ", ".join(f"{k} = {v}" for k, v in self.updates.items())
        elif self.kind == "speed":
            what = f"speed x{self.value:g}"
        else:
            what = self.kind + (f" ({self.note})" if self.note else "")
        return f"run {self.run}, t = {self.t_s:.3f} s: {what}"


@dataclass(frozen=True)
class Session:
    """A start preset and the changes applied after it; ``steps`` rows in all, their digest."""

    start: Preset
    changes: tuple[Change, ...]
    steps: int
    digest: str = ""  # "sha256:<hex>" of the rows (float64, native order), "" if unknown
    name: str = ""  # the start preset's name, for people
    truncated: bool = False  # the recorder hit MAX_CHANGES and stopped at ``steps``


@dataclass(frozen=True)
class AppliedChange:
    """One key of a parameter change applied to the running simulation (a "set", key by key).

    A run is reproduced exactly by its start preset (the preset at its last restart) and its
    changes: step from t = 0 and, right before stepping frame ``frame``, apply every change of that
    frame (``Simulation.set_params`` with the preset they produce). Changes that restart the run
    (noise seed, Load) are not changes of a run: they start a new one.

    t_s: simulated time of the first frame stepped with the new value, s.
    frame: index of that frame (``Simulation.frame`` when it was applied).
    key: dotted preset key (``controller.x.k0``, ``camera.euler_deg``).
    old, new: the value before and after, in TOML-ready form (numbers, strings, lists).
    """

    t_s: float
    frame: int
    key: str
    old: object
    new: object


def share_unchanged(new: BaseModel, old: BaseModel) -> BaseModel:
    """``new``, re-using ``old``'s objects for every equal part, so a stored snapshot costs only
    what changed (a preset is about 18 KB; a one-gain change then keeps about 2 KB)."""
    update = {}
    for name in type(new).model_fields:
        a, b = getattr(new, name), getattr(old, name)
        if a is b:
            continue
        if a == b:
            update[name] = b
        elif isinstance(a, BaseModel) and type(a) is type(b):
            update[name] = share_unchanged(a, b)
    return new.model_copy(update=update) if update else new


def preset_changes(old: Preset, new: Preset) -> list[tuple[str, object, object]]:
    """(dotted key, old value, new value) for every leaf that differs, in the preset's order."""
    a, b = flatten(to_dict(old)), flatten(to_dict(new))
    return [(k, a.get(k), b.get(k)) for k in {**a, **b} if a.get(k) != b.get(k)]


def flatten(data: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Dotted keys of a nested preset dict (lists stay whole values)."""
    out: dict[str, Any] = {}
    for key, value in data.items():
        dotted = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(flatten(value, dotted + "."))
        else:
            out[dotted] = value
    return out


def preset_diff(old: Preset, new: Preset) -> dict[str, Any] | None:
    """The dotted keys that turn ``old`` into ``new``, or None when keys were removed.

    The result is checked: applying it to ``old`` the way replay does must give ``new`` exactly.
    """
    a, b = flatten(to_dict(old)), flatten(to_dict(new))
    if set(a) - set(b):
        return None
    diff = {k: v for k, v in b.items() if a.get(k, _MISSING) != v}
    try:
        if preset_from_dict(to_dict(old), "session", diff) != new:
            return None
    except PresetError:
        return None
    return diff


_MISSING = object()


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


# -- files ----------------------------------------------------------------------------------------
class _ChangeModel(BaseModel):
    model_config = ConfigDict(extra="forbid")
    step: int = Field(ge=0)
    run: int = Field(ge=0)
    frame: int = Field(ge=0)
    t_s: float = Field(allow_inf_nan=False)
    kind: Literal["set", "reset", "play", "pause", "speed"]
    set: dict[str, Any] = Field(default_factory=dict)
    preset: dict[str, Any] | None = None
    value: float | None = Field(default=None, allow_inf_nan=False)
    note: str = Field(default="", max_length=200)


class _HeaderModel(BaseModel):
    model_config = ConfigDict(extra="forbid")
    format: Literal["handeye-session"]
    version: Literal[1]
    steps: int = Field(ge=0)
    digest: str = Field(default="", max_length=80)
    name: str = Field(default="", max_length=200)
    truncated: bool = False
    changes: int = Field(ge=0)


def dumps(session: Session) -> str:
    """The TOML text of a session; loads(dumps(s)) == s."""
    changes = []
    for c in session.changes:
        entry: dict[str, Any] = {"step": c.step, "run": c.run, "frame": c.frame, "t_s": c.t_s,
                                 "kind": c.kind}
        if c.note:
            entry["note"] = c.note
        if c.value is not None:
            entry["value"] = c.value
        if c.updates:
            entry["set"] = dict(c.updates)
        if c.preset is not None:
            entry["preset"] = to_dict(c.preset)
        changes.append(entry)
    data = {
        "session": {"format": SESSION_FORMAT, "version": SESSION_VERSION, "steps": session.steps,
                    "digest": session.digest, "name": session.name,
                    "truncated": session.truncated, "changes": len(session.changes)},
        "start": to_dict(session.start),
        "change": changes,
    }
    header = ("# handeye tuning session: the start preset and every live change, at the step it "
              "applied.\n# Replay: handeye-dashboard replay THIS.toml --out trace.npz "
              "(README, \"Tuning sessions\").\n")
    return header + tomli_w.dumps(data)


def loads(text: str, source: str = "<session>") -> Session:
    """Parse and validate session TOML; raises SessionError naming the field and the rule."""
    if len(text.encode("utf-8", "replace")) > MAX_SESSION_BYTES:
        raise SessionError([f"{source}: larger than {MAX_SESSION_BYTES >> 20} MB: refused"])
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SessionError([f"{source}: invalid TOML: {exc}"]) from None
    problems: list[str] = []
    extra = set(data) - {"session", "start", "change"}
    if extra:
        problems.append(f"{source}: {', '.join(sorted(extra))}: unknown table (expected session, "
                        "start, change)")
    if not isinstance(data.get("session"), dict):
        raise SessionError(problems + [f"{source}: [session]: missing: not a handeye session"])
    try:
        head = _HeaderModel.model_validate(data["session"])
    except ValidationError as exc:
        raise SessionError(problems + [line.replace(f"{source}: ", f"{source}: session.", 1)
                                       for line in format_validation_error(exc, source)]) from None
    if not isinstance(data.get("start"), dict):
        raise SessionError(problems + [f"{source}: [start]: missing: the start preset"])
    try:
        start = preset_from_dict(data["start"], f"{source}: start")
    except PresetError as exc:
        raise SessionError(problems + exc.problems) from None
    raw = data.get("change", [])
    if not isinstance(raw, list):
        raise SessionError(problems + [f"{source}: change: must be an array of tables [[change]]"])
    if len(raw) > MAX_CHANGES:
        raise SessionError(problems + [f"{source}: change: {len(raw)} changes, at most "
                                       f"{MAX_CHANGES} are allowed"])
    if len(raw) != head.changes:
        problems.append(f"{source}: session.changes: says {head.changes} but the file holds "
                        f"{len(raw)} (a cut or edited file)")
    changes: list[Change] = []
    last_step = 0
    for i, item in enumerate(raw):
        where = f"{source}: change[{i}]"
        try:
            m = _ChangeModel.model_validate(item)
        except ValidationError as exc:
            problems += [line.replace(f"{source}: ", f"{where}.", 1)
                         for line in format_validation_error(exc, source)]
            continue
        preset = None
        if m.preset is not None:
            try:
                preset = preset_from_dict(m.preset, f"{where}.preset")
            except PresetError as exc:
                problems += exc.problems
                continue
        if m.step < last_step:
            problems.append(f"{where}.step: must not be smaller than the step before "
                            f"(got {m.step} after {last_step})")
        if m.step > head.steps:
            problems.append(f"{where}.step: must be <= session.steps = {head.steps} "
                            f"(got {m.step})")
        if m.kind == "speed" and m.value is None:
            problems.append(f"{where}.value: missing: a speed change needs its value")
        last_step = max(last_step, m.step)
        changes.append(Change(m.step, m.run, m.frame, m.t_s, m.kind, m.set, preset, m.value,
                              m.note))
    if problems:
        raise SessionError(problems)
    return Session(start, tuple(changes), head.steps, head.digest, head.name, head.truncated)


# -- replay ---------------------------------------------------------------------------------------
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
        raise SessionError([f"session of {n} steps is longer than the limit of {max_steps} "
                            f"({n * len(COLUMNS) * 8 / 1e6:.0f} MB of rows); pass --max-steps "
                            f"{n} to allow it"])
    sim = Simulation(session.start, record=False)
    preset = session.start
    rows = np.empty((n, len(COLUMNS)))
    runs = np.empty(n, dtype=np.int64)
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
    np.savez_compressed(path, **{name: result.rows[:, i] for i, name in enumerate(COLUMNS)},
                        run=result.run)
