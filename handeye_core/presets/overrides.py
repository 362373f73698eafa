"""Dotted-key overrides of a preset: ``--set KEY=VALUE`` parsing, reading and setting a key.

``camera.euler_deg.0`` indexes a list; a key the models do not know is set anyway and reported,
with a suggestion, when the preset is validated (codec.preset_from_dict).
"""

from __future__ import annotations

import copy
from collections.abc import Iterable, Mapping
from typing import Any

from ..errors import PresetError, clip
from ..params import Preset
from .bounds import parse_toml


def parse_value(text: str, source: str = "--set value") -> Any:
    """A ``--set`` value: a TOML value if it parses as one (1e-3, true, [1, 2]), else a string.

    Bounded like a preset file (bounds.parse_toml): a value larger than a preset, or nested
    deeper, is refused (PresetError naming ``source``) before tomllib sees it."""
    try:
        return parse_toml(f"v = {text}", source, noun="preset value")["v"]
    except PresetError as exc:
        if exc.problems[0].startswith(f"{source}: invalid TOML"):
            return text  # not a TOML value: the text itself
        raise


def _default_at(path: list[str]) -> Any:
    node: Any = Preset().model_dump(mode="json")
    for part in path:
        node = node[int(part)] if isinstance(node, list) else node[part]
    return copy.deepcopy(node)


def get_key(preset: Preset, key: str) -> Any:
    """The value at a dotted key (``controller.x.k0``, ``camera.euler_deg.0``) of a preset."""
    node: Any = preset
    for part in key.split("."):
        node = node[int(part)] if part.isdigit() else getattr(node, part)
    return node


def apply_overrides(data: dict[str, Any], overrides: Mapping[str, Any], source: str) -> dict[str, Any]:
    """A copy of the raw preset ``data`` with dotted keys set (``camera.euler_deg.0`` indexes a list)."""
    data = copy.deepcopy(data)
    for key, value in overrides.items():
        parts = key.split(".")
        if not all(parts):
            raise PresetError([f"{source}: {clip(key)}: not a dotted key"])
        node: Any = data
        for depth, part in enumerate(parts[:-1]):
            nxt = parts[depth + 1]
            if isinstance(node, list):
                if not part.isdigit() or int(part) >= len(node):
                    raise PresetError([f"{source}: {clip(key)}: index out of range "
                                       f"(list of {len(node)})"])
                node = node[int(part)]
                continue
            if not isinstance(node, dict):
                raise PresetError([f"{source}: {clip(key)}: {clip('.'.join(parts[:depth]))} "
                                   "is not a table"])
            if part not in node:
                try:
                    node[part] = _default_at(parts[: depth + 1]) if nxt.isdigit() else {}
                except (KeyError, IndexError, ValueError, TypeError):
                    node[part] = {}  # an unknown name: reported with a suggestion on validation
            node = node[part]
        last = parts[-1]
        if isinstance(node, list):
            if not last.isdigit() or int(last) >= len(node):
                raise PresetError([f"{source}: {clip(key)}: index out of range (list of {len(node)})"])
            node[int(last)] = value
        elif isinstance(node, dict):
            node[last] = value
        else:
            raise PresetError([f"{source}: {clip(key)}: {clip('.'.join(parts[:-1]))} is not a table"])
    return data


def parse_set_args(items: Iterable[str]) -> dict[str, Any]:
    """``["a.b=1", ...]`` from the command line into {"a.b": 1}; raises PresetError on a bad item."""
    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise PresetError([f"--set {clip(item)}: must be KEY=VALUE"])
        out[key.strip()] = parse_value(value.strip(), f"--set {clip(key.strip())}")
    return out
