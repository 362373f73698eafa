"""The session file: TOML text in and out, validated field by field (SessionError names each)."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

import tomli_w
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from ..errors import PresetError, SessionError
from ..files import read_regular_bytes
from ..presets import format_validation_error, parse_toml, preset_from_dict, to_dict
from .model import MAX_CHANGES, MAX_SESSION_BYTES, MAX_SESSION_NESTING, SESSION_FORMAT, SESSION_VERSION, Change, Session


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
              "(docs/reports-and-sessions.md).\n")
    return header + tomli_w.dumps(data)


def _check_size(size: int, source: str) -> None:
    if size > MAX_SESSION_BYTES:
        raise SessionError([f"{source}: too large for a session ({size:,} bytes; the limit is "
                            f"{MAX_SESSION_BYTES:,})"])


def read_session_bytes(path: str | Path) -> bytes:
    """The bytes of a session file: a regular file of at most MAX_SESSION_BYTES, never blocking
    (files.read_regular_bytes: a FIFO, device or directory is refused unopened)."""
    return read_regular_bytes(path, _check_size, "session", SessionError)


def load(path: str | Path) -> Session:
    """Read and validate a session file (the bounded reader, then loads)."""
    return loads(read_session_bytes(path), str(path))


def loads(text: str | bytes, source: str = "<session>") -> Session:
    """Parse and validate session TOML (text, or the bytes of a file or upload); raises
    SessionError naming the field and the rule. Size, UTF-8 and nesting are checked before the
    TOML is parsed (presets.parse_toml, the bounded parse of preset files too)."""
    data = parse_toml(text, source, max_bytes=MAX_SESSION_BYTES, max_nesting=MAX_SESSION_NESTING,
                      noun="session", error=SessionError)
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
