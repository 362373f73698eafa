"""Argument checking shared by the subcommands: one clear line and exit 2 for every bad argument.

- :class:`Parser` prints an argparse error as one line (``handeye-dashboard run: --duration:
  ...``) instead of the usage block, and exits 2.
- :func:`number` builds argparse types that refuse NaN, infinities and values out of range.
- :func:`check_output` checks an output path before any work is done; :func:`writing` turns an
  ``OSError`` raised while writing into a line naming the user's path (never a temporary file's).
- :func:`print_problems` prints problem lines with bounds: at most MAX_LINES lines of at most
  MAX_LINE_CHARS characters, then "… and N more".
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import NoReturn

#: Problem lines printed at most; the rest are counted ("… and N more").
MAX_LINES = 20
#: Characters of one printed problem line at most (a line holding a huge echoed value is cut).
MAX_LINE_CHARS = 300


class UsageError(Exception):
    """A bad command-line argument; ``problems`` holds one readable line per problem (exit 2)."""

    def __init__(self, problems: str | Sequence[str]):
        self.problems = [problems] if isinstance(problems, str) else list(problems)
        super().__init__("\n".join(self.problems))


class Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line on stderr (and exit 2), not the usage block."""

    def error(self, message: str) -> NoReturn:
        print(f"{self.prog}: {message} (see {self.prog} --help)", file=sys.stderr)
        raise SystemExit(2)


def print_problems(problems: Sequence[str], file=None) -> None:  # noqa: ANN001
    """Print problem lines on stderr, bounded: MAX_LINES lines, each cut to MAX_LINE_CHARS."""
    out = sys.stderr if file is None else file
    # A list already bounded upstream (20 lines and its own "… and N more") prints as it is.
    shown = problems if len(problems) <= MAX_LINES + 1 else problems[:MAX_LINES]
    for line in shown:
        if len(line) > MAX_LINE_CHARS:
            line = line[: MAX_LINE_CHARS - 1] + "…"
        print(line, file=out)
    if len(shown) < len(problems):
        print(f"… and {len(problems) - len(shown)} more", file=out)


def number(kind: type = float, *, gt: float | None = None, ge: float | None = None,
           le: float | None = None) -> Callable[[str], float]:
    """An argparse type: a finite ``kind`` (float or int) within the given bounds."""

    def parse(text: str) -> float:
        try:
            value = kind(text)
        except ValueError:
            what = "a whole number" if kind is int else "a number"
            raise argparse.ArgumentTypeError(f"must be {what} (got {text[:80]!r})") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"must be a finite number (got {text[:80]})")
        rules = [(gt, lambda b: value > b, ">"), (ge, lambda b: value >= b, ">="),
                 (le, lambda b: value <= b, "<=")]
        for bound, ok, sign in rules:
            if bound is not None and not ok(bound):
                raise argparse.ArgumentTypeError(f"must be {sign} {bound:g} (got {text[:80]})")
        return value

    parse.__name__ = kind.__name__  # argparse names the type in its messages
    return parse


def check_output(flag: str, path: str | Path, suffixes: Sequence[str] | None = None,
                 what: str = "") -> Path:
    """Refuse an output path that cannot be written, before any work is done.

    ``suffixes`` are the file endings allowed (None: any); ``what`` says what the file is
    ("trace files end in .csv or .npz").
    """
    path = Path(path)
    if suffixes is not None and path.suffix not in suffixes:
        raise UsageError(f"{flag} {path}: {what}")
    parent = path.parent if str(path.parent) else Path(".")
    if path.is_dir():
        raise UsageError(f"{flag} {path}: is a directory; give a file name")
    if not parent.exists():
        raise UsageError(f"{flag} {path}: the folder {parent} does not exist")
    if not parent.is_dir():
        raise UsageError(f"{flag} {path}: {parent} is not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise UsageError(f"{flag} {path}: cannot write into {parent} (permission denied)")
    try:  # the writers put a temporary file next to it: try that now, not after the work
        fd, probe = tempfile.mkstemp(dir=parent, prefix=f".{path.name}.", suffix=".tmp")
    except OSError as exc:
        raise UsageError(f"{flag} {path}: cannot write into {parent}: "
                         f"{exc.strerror or type(exc).__name__}") from None
    os.close(fd)
    os.unlink(probe)
    return path


def check_output_folder(flag: str, path: str | Path) -> Path:
    """An output folder made ready before any work is done: created if missing, and refused in
    one line when it is a file, cannot be created or cannot be written into."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise UsageError(f"{flag} {path}: exists and is not a folder")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"{flag} {path}: cannot create the folder: "
                         f"{exc.strerror or type(exc).__name__}") from None
    try:  # the writers put temporary files in it: try that now, not after the work
        fd, probe = tempfile.mkstemp(dir=path, prefix=".probe.", suffix=".tmp")
    except OSError as exc:
        raise UsageError(f"{flag} {path}: cannot write into it: "
                         f"{exc.strerror or type(exc).__name__}") from None
    os.close(fd)
    os.unlink(probe)
    return path


@contextmanager
def writing(flag: str, path: str | Path) -> Iterator[None]:
    """Turn an OSError raised inside into a UsageError naming the user's ``path``.

    The writers write a temporary file next to ``path`` and rename it; the error must name the
    path the user gave, not that temporary file.
    """
    try:
        yield
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        raise UsageError(f"{flag} {path}: cannot write: {reason}") from None
