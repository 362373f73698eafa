"""The on-screen preset, shared by every browser tab: validated edits applied one at a time.

Every GUI change goes through :meth:`PresetEditor.change`: the dotted keys are applied to the last
valid preset and validated by the pydantic models (so cross-field rules run too). A valid result is
published to the runner as a new immutable snapshot; an invalid one is refused with the model's
own problem lines and nothing changes. Edits are serialised by one lock, so two tabs editing at
once cannot lose or mix changes.

Controls set from the server (loading a preset, linking X and Y, reverting a refused value) fire
their own on_update callbacks synchronously in the same thread; :meth:`syncing` marks that thread
so those echoes are ignored instead of looping.
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Callable, Iterator, Mapping
from typing import Any

from handeye_core import laws
from handeye_core.params import Preset
from handeye_core.presets import PresetError, preset_from_dict, to_dict

from app.runtime.runner import Runner

SOURCE = "on screen"


class PresetEditor:
    """Holds the on-screen preset and the preset it was loaded from."""

    def __init__(self, runner: Runner, preset: Preset, loaded_name: str):
        self.runner = runner
        self._lock = threading.RLock()
        self._local = threading.local()
        self.preset = preset  # the last valid on-screen preset
        self.loaded = preset  # as loaded / saved, to show what differs
        self.loaded_name = loaded_name
        self._listeners: list[Callable[[Preset], None]] = []
        self._load_listeners: list[Callable[[str], None]] = []
        self.loads = 0  # how many presets were loaded (Load, upload): a result keeps its number

    @property
    def lock(self) -> threading.RLock:
        """Held while an edit is applied; hold it to read a control and apply it as one step."""
        return self._lock

    # -- echo guard -------------------------------------------------------------------------------
    @contextlib.contextmanager
    def syncing(self) -> Iterator[None]:
        """Within this block, control callbacks in this thread are echoes and must do nothing."""
        depth = getattr(self._local, "depth", 0)
        self._local.depth = depth + 1
        try:
            yield
        finally:
            self._local.depth = depth

    def is_syncing(self) -> bool:
        return getattr(self._local, "depth", 0) > 0

    def add_listener(self, fn: Callable[[Preset], None]) -> None:
        """``fn(preset)`` runs (inside :meth:`syncing`) after every accepted change."""
        self._listeners.append(fn)

    def add_load_listener(self, fn: Callable[[str], None]) -> None:
        """``fn(name)`` runs (inside :meth:`syncing`) after a whole new preset was loaded: a
        result computed on the preset before (tune, sweep) no longer belongs to the screen."""
        self._load_listeners.append(fn)

    # -- edits ------------------------------------------------------------------------------------
    def change(self, updates: Mapping[str, Any], reset: bool = False) -> list[str]:
        """Apply dotted-key updates; returns [] when accepted, else the problem lines (no change)."""
        with self._lock:
            try:
                new = preset_from_dict(to_dict(self.preset), SOURCE, dict(updates))
            except PresetError as exc:
                self._notify(self.preset)  # put refused controls back to the valid value
                return exc.problems
            self.preset = new
            self.runner.publish(new, reset=reset)
            self._notify(new)
            return []

    def replace(self, preset: Preset, name: str) -> None:
        """Show a whole new preset (load or upload): restarts the run with it."""
        with self._lock:
            self.preset = self.loaded = preset
            self.loaded_name = name
            self.runner.load(preset, name)  # a new session record, named after it
            self.loads += 1
            self._notify(preset)
            with self.syncing():
                for fn in self._load_listeners:
                    fn(name)

    def show(self, preset: Preset, name: str | None = None) -> None:
        """Show a preset the runner already uses (a session played back): nothing is published."""
        with self._lock:
            self.preset = preset
            if name is not None:
                self.loaded, self.loaded_name = preset, name
            self._notify(preset)

    def mark_saved(self, name: str, saved: Preset | None = None, shown: Preset | None = None) -> None:
        """The preset was saved as ``name``; it becomes the reference for "differs".

        ``saved`` is what was written (the on-screen ``shown`` plus the [expect] it was saved
        with). If the screen still shows ``shown``, the on-screen preset and the run take that
        [expect] too (it changes nothing in the simulation, so the run simply continues). If the
        screen changed during the save, the saved preset is the reference and the later edits show
        as differences.
        """
        with self._lock:
            if saved is None:
                saved = self.preset
            if shown is None or self.preset == shown:
                if saved != self.preset:
                    self.runner.publish(saved)
                self.preset = saved
            self.loaded, self.loaded_name = saved, name
            self._notify(self.preset)

    def _notify(self, preset: Preset) -> None:
        with self.syncing():
            for fn in self._listeners:
                fn(preset)

    # -- what differs -----------------------------------------------------------------------------
    def _law_keys(self) -> list[str]:
        """Every field of the on-screen law's table, dotted below [controller] (the ADRC's
        x.k0, ..., the LADRC's ladrc.discretisation, ladrc.x.omega_o, ...)."""
        law = laws.facts(self.preset.controller.kind)
        return [f"{law.table}.{name}".removeprefix("controller.")
                for name in laws.field_names(law.kind)]

    def _law_differences(self) -> list[tuple[str, Any, Any]]:
        """(key, loaded, on screen) for every field of the on-screen law's table that differs."""
        out = []
        for key in self._law_keys():
            a, b = (_dotted(preset.controller, key) for preset in (self.loaded, self.preset))
            if a != b:
                out.append((key, a, b))
        return out

    def gain_differences(self) -> list[tuple[str, float, float]]:
        """(key, loaded, on screen) for every gain (a number) of the on-screen preset's law that
        differs from the loaded preset, keys dotted below [controller] (x.k0, ladrc.x.b0)."""
        return [(k, a, b) for k, a, b in self._law_differences() if _number(a) and _number(b)]

    def other_differences(self) -> list[str]:
        """Top-level sections, and keys of [controller], other than the gains that differ from
        the loaded preset (of the law's table: its fields that are no number)."""
        out = []
        for section in type(self.preset).model_fields:
            if section == "controller":  # the law's gains are listed by gain_differences
                law = self._law_differences()
                tables = {key.split(".")[0] for key in self._law_keys()}  # x, y; ladrc
                la, lb = self.loaded.controller, self.preset.controller
                for name in type(la).model_fields:
                    if name not in tables and getattr(la, name) != getattr(lb, name):
                        out.append(f"controller.{name}")
                out += [f"controller.{k}" for k, a, b in law if not (_number(a) and _number(b))]
                continue
            if getattr(self.loaded, section) != getattr(self.preset, section):
                out.append(section)
        return out


def _dotted(section: Any, key: str) -> Any:
    """The value of a dotted key below ``section`` ("x.k0" of a ControllerParams)."""
    for part in key.split("."):
        section = getattr(section, part)
    return section


def _number(value: Any) -> bool:
    """A gain's value: an int or a float, not a flag."""
    return isinstance(value, (int, float)) and not isinstance(value, bool)
