"""Where the dashboard and the CLI keep user presets: never beside the built-ins.

The built-in presets are read-only package data (``handeye_presets``, the repository's presets/).
User presets live in ``--presets-dir`` or, by default, in the platform's user data folder, in a
checkout too, so that saving never writes into the package and ``pytest`` validates only what ships.
"""

from __future__ import annotations

import os
from pathlib import Path


def default_presets_dir() -> Path:
    """$XDG_DATA_HOME/handeye/presets (default ~/.local/share/handeye/presets).

    Created when first needed (serve creates it), not here. A relative or empty $XDG_DATA_HOME is
    ignored, as the XDG base directory specification says.
    """
    xdg = os.environ.get("XDG_DATA_HOME", "")
    base = Path(xdg) if xdg and Path(xdg).is_absolute() else Path.home() / ".local" / "share"
    return base / "handeye" / "presets"
