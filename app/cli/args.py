"""Argument checking shared by the subcommands: one clear line and exit 2 for every bad argument.

- :class:`Parser` prints an argparse error as one line (``handeye-dashboard run: --duration:
  ...``) instead of the usage block, and exits 2.
- :func:`number` builds argparse types that refuse NaN, infinities and values out of range.
- :func:`check_output`, :func:`check_output_folder` check an output path before any work is done;
  :func:`writing` turns an ``OSError`` raised while writing into a line naming the user's path
  (never a temporary file's). They are the core's (handeye_core/files.py), raising OutputError.
- :func:`print_problems` prints problem lines with bounds: at most MAX_LINES lines of at most
  MAX_LINE_CHARS characters, then "… and N more".
"""

from __future__ import annotations

import argparse
import math
import re
import sys
from collections.abc import Callable, Sequence
from typing import NoReturn

from handeye_core.errors import MAX_VALUE_CHARS, clip
from handeye_core.files import check_output, check_output_folder, writing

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
        # argparse echoes the user's words whole ("unrecognized arguments: ..."): each is cut
        # like a value in a problem line, and the line itself like any problem line.
        print_problems([f"{self.prog}: {cut_words(message)} (see {self.prog} --help)"])
        raise SystemExit(2)


def cut_words(text: str) -> str:
    """``text`` with every word longer than MAX_VALUE_CHARS cut (an echoed value or path)."""
    return re.sub(r"\S{%d,}" % (MAX_VALUE_CHARS + 1), lambda m: clip(m.group()), text)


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


__all__ = ["MAX_LINES", "MAX_LINE_CHARS", "Parser", "UsageError", "check_output",
           "check_output_folder", "number", "print_problems", "writing"]
