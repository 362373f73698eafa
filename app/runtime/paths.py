"""Where the dashboard and the CLI look for user presets."""

from __future__ import annotations

import os
from pathlib import Path

_REPO = Path(__file__).resolve().parents[2]


def default_presets_dir() -> Path:
    """The repository's presets/ when running from a checkout, else a per-user folder.

    The user folder is $XDG_DATA_HOME/handeye/presets (default ~/.local/share/handeye/presets);
    it is created when first needed, not here.
    """
    if (_REPO / "pyproject.toml").is_file() and (_REPO / "presets" / "paper-simulation.toml").is_file():
        return _REPO / "presets"
    base = Path(os.environ.get("XDG_DATA_HOME") or Path.home() / ".local" / "share")
    return base / "handeye" / "presets"
