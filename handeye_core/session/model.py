"""What a session is, as data: its changes (:class:`Change`), the session (:class:`Session`) and
one applied key change of a run (:class:`AppliedChange`), with the bounds of a session."""

from __future__ import annotations

import hashlib
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from ..params import Preset

SESSION_FORMAT = "handeye-session"
SESSION_VERSION = 1
MAX_CHANGES = 2000  # changes kept per session; then the session ends (see module docstring)
MAX_RUN_CHANGES = 10_000  # key changes kept per run for its markers; beyond: not re-runnable
NOT_RUN_KEYS = ("meta.", "expect.")  # preset sections that do not reach the simulation
#: Deepest nesting of a session file: a preset's own (presets.MAX_NESTING) below [[change]] tables.
MAX_SESSION_NESTING = 24
MAX_SESSION_BYTES = 8 << 20  # a session file larger than this is refused unread
DEFAULT_MAX_STEPS = 2_000_000  # replay refuses longer sessions unless asked (288 MB of rows)
KINDS = ("set", "reset", "play", "pause", "speed")
_EMPTY_DIGEST = "sha256:" + hashlib.sha256(b"").hexdigest()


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
