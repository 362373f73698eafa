"""Differences between two presets: the dotted keys that changed, and snapshots that share what
did not (so the recorder keeps each change at the cost of what changed)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from pydantic import BaseModel

from ..errors import PresetError
from ..params import Preset
from ..presets import preset_from_dict, to_dict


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
