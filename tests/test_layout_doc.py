"""docs/layout.md lists every module of handeye_core and app at its path, and nothing that is gone.

The layout's tree is read as it is written: two spaces of indent per folder level, a folder
ending in ``/``, several modules of one folder on one line separated by ``, ``, and the
description after a gap of two or more spaces (a line of description only continues the one
above).
"""

from __future__ import annotations

import fnmatch
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("handeye_core", "app")


def listed_paths() -> set[str]:
    """Every path the layout's first code block names (folders end in /)."""
    text = (ROOT / "docs" / "layout.md").read_text(encoding="utf-8")
    block = text.split("```", 2)[1].splitlines()[1:]
    stack: list[tuple[int, str]] = []
    out: set[str] = set()
    for line in block:
        if not line.strip():
            continue
        indent = len(line) - len(line.lstrip(" "))
        names = re.split(r"\s{2,}", line.strip(), maxsplit=1)[0]
        entries = [n.strip() for n in names.split(",")]
        if not all(re.fullmatch(r"[\w.\-*]+/?(\.\w+)?", e) for e in entries) or \
                not any(e.endswith(("/", ".py", ".toml", ".c")) for e in entries):
            continue  # a continuation of the description above
        while stack and stack[-1][0] >= indent:
            stack.pop()
        base = "".join(name for _, name in stack)
        for e in entries:
            out.add(base + e)
        folder = [e for e in entries if e.endswith("/")]
        if folder:
            stack.append((indent, folder[0]))
    return out


def modules() -> set[str]:
    return {str(p.relative_to(ROOT)) for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py")
            if "__pycache__" not in p.parts and p.name not in ("__init__.py", "__main__.py")}


def test_every_module_is_listed_in_the_layout() -> None:
    """A module is listed by its path, or by a folder's ``*.py`` (laws/: one law each)."""
    listed = listed_paths()
    missing = sorted(m for m in modules() - listed
                     if not any("*" in p and fnmatch.fnmatch(m, p) for p in listed))
    assert not missing, f"docs/layout.md does not list: {', '.join(missing)}"


def test_every_module_the_layout_lists_exists() -> None:
    listed = {p for p in listed_paths() if p.endswith(".py") and p.startswith(PACKAGES)
              and "*" not in p}
    patterns = [p for p in listed_paths() if "*" in p]
    assert all((ROOT / p).parent.is_dir() for p in patterns), patterns
    gone = sorted(p for p in listed if not (ROOT / p).is_file())
    assert not gone, f"docs/layout.md lists modules that do not exist: {', '.join(gone)}"


def test_the_parser_reads_a_nested_tree() -> None:
    """The reader itself, on the layout's own first lines: a module two levels down is found."""
    paths = listed_paths()
    assert "handeye_core/kernel.py" in paths and "app/gui/panels/live.py" in paths
    assert "handeye_core/camera.py" in paths and "handeye_core/arm.py" in paths  # one line, two
