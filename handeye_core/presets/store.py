"""Where presets live: the built-ins shipped with the package, a presets folder, atomic saves.

A name typed by a user is a plain file name (:func:`safe_preset_path`): it can never reach outside
the presets folder. :func:`resolve` turns a command-line spec (a path, a folder name or a
built-in name) into a preset.
"""

from __future__ import annotations

import os
import re
from collections.abc import Mapping
from importlib import resources
from pathlib import Path
from typing import Any

from ..errors import PresetError
from ..files import atomic_write_text, path_refusal
from ..params import Preset
from .codec import dumps, load, loads
from .problems import suggest

BUILTIN_PACKAGE = "handeye_presets"
DEFAULT_PRESET = "paper-simulation"
_NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")


def save(preset: Preset, path: str | Path, expect_comment: str = "") -> None:
    """Save a preset atomically (see atomic_write_text for the file's mode)."""
    atomic_write_text(path, dumps(preset, expect_comment))


def safe_preset_path(folder: str | Path, name: str) -> Path:
    """The file a preset called ``name`` is saved to inside ``folder``; refuses anything else.

    A name is a plain file name (letters, digits, ``_ . -``, at most 64, no leading dot),
    optionally ending in ``.toml``; it can never reach outside ``folder``.
    """
    stem = name.strip()
    if stem.endswith(".toml"):
        stem = stem[: -len(".toml")]
    if not _NAME_RE.match(stem) or ".." in stem:
        raise PresetError([f"preset name {name!r}: must be a plain file name of letters, digits, "
                           f"'_', '-' and '.' (at most 64, not starting with '.')"])
    try:
        folder = Path(folder).resolve()
        path = (folder / f"{stem}.toml").resolve()
    except (RuntimeError, OSError) as exc:  # RuntimeError: a symlink loop (Python < 3.13)
        why = "a symlink loop" if isinstance(exc, RuntimeError) else (exc.strerror or str(exc))
        raise PresetError([f"preset name {name!r}: cannot resolve {stem}.toml in {folder}: "
                           f"{why}"]) from None
    if path.parent != folder:
        raise PresetError([f"preset name {name!r}: must stay inside {folder}"])
    return path


def builtin_names() -> list[str]:
    """Names of the presets shipped with the package."""
    root = resources.files(BUILTIN_PACKAGE)
    return sorted(p.name[: -len(".toml")] for p in root.iterdir() if p.name.endswith(".toml"))


def builtin_text(name: str) -> str:
    """The TOML text of a built-in preset."""
    return resources.files(BUILTIN_PACKAGE).joinpath(f"{name}.toml").read_text(encoding="utf-8")


def load_builtin(name: str, overrides: Mapping[str, Any] | None = None) -> Preset:
    """Load a built-in preset by name."""
    if name not in builtin_names():
        raise PresetError([f"{name}: unknown preset{_did_you_mean(name)} (built-ins: "
                           f"{', '.join(builtin_names())})"])
    return loads(builtin_text(name), f"builtin:{name}", overrides)


def resolve(spec: str, presets_dir: str | Path | None = None,
            overrides: Mapping[str, Any] | None = None) -> tuple[str, Preset]:
    """Load a preset given as a path, a name in ``presets_dir``, or a built-in name.

    ``builtin:NAME`` (the label this returns for a built-in) always means the built-in.
    Returns (source label, preset).
    """
    if spec.startswith("builtin:"):
        return spec, load_builtin(spec.removeprefix("builtin:"), overrides)
    refused = path_refusal("", spec) or (presets_dir is not None
                                         and path_refusal("presets folder", presets_dir))
    if refused:
        raise PresetError([refused])
    path = Path(spec)
    if path.suffix == ".toml" and path.exists() or os.sep in spec:
        return str(path), load(path, overrides)
    stem = spec[:-5] if spec.endswith(".toml") else spec
    if presets_dir is not None:
        candidate = Path(presets_dir) / f"{stem}.toml"
        if candidate.is_file():  # a directory or FIFO of that name is no preset: use the built-in
            return str(candidate), load(candidate, overrides)
    if stem in builtin_names():
        return f"builtin:{stem}", load_builtin(stem, overrides)
    if path.exists():
        return str(path), load(path, overrides)
    mine = [p.stem for p in list_folder(presets_dir)] if presets_dir is not None else []
    raise PresetError([f"{spec}: unknown preset{_did_you_mean(stem, mine)}: not a file, and not "
                       f"a built-in ({', '.join(builtin_names())})"])


def _did_you_mean(name: str, mine: list[str] | None = None) -> str:
    """`` (did you mean NAME?)`` for the closest built-in or folder preset name, else ""."""
    hint = suggest(name, [*builtin_names(), *(mine or [])])
    return f" (did you mean {hint}?)" if hint else ""


def list_folder(folder: str | Path) -> list[Path]:
    """The ``*.toml`` entries of a folder, sorted by name (not opened: a FIFO is listed, and
    refused when loaded)."""
    try:
        return sorted(Path(e.path) for e in os.scandir(folder)
                      if e.name.endswith(".toml") and not e.name.startswith("."))
    except OSError:
        return []
