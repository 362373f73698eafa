"""The errors of bad input: one readable line per problem, bounded in count and length.

Lowest layer (imports nothing of handeye_core): every module that refuses input raises one of
these, so a caller (command line, dashboard) shows ``exc.problems`` line by line and loses nothing.
"""

from __future__ import annotations

#: Problem lines shown at most; the rest are counted in one "... and N more" line.
MAX_PROBLEMS = 20
#: Longest echoed value (and key part) in a problem line, characters.
MAX_VALUE_CHARS = 80
MAX_LINE_CHARS = 4 * MAX_VALUE_CHARS


def clip(text: str, limit: int = MAX_VALUE_CHARS) -> str:
    """``text`` cut to ``limit`` characters, the cut marked with an ellipsis."""
    return text if len(text) <= limit else text[: limit - 1] + "…"


class PresetError(ValueError):
    """A preset that cannot be used; ``problems`` holds one readable line per problem.

    At most :data:`MAX_PROBLEMS` lines are kept, then one line "… and N more" (``more`` counts
    problems the caller did not even format); no line is longer than a few hundred characters.
    """

    def __init__(self, problems: list[str], more: int = 0):
        lines = [clip(str(line), MAX_LINE_CHARS) for line in problems[:MAX_PROBLEMS]]
        hidden = len(problems) - len(lines) + more
        if hidden > 0:
            lines.append(f"… and {hidden} more")
        super().__init__("\n".join(lines))
        self.problems = lines


class SessionError(ValueError):
    """A session that cannot be used; ``problems`` holds one readable line per problem."""

    def __init__(self, problems: list[str]):
        super().__init__("\n".join(problems))
        self.problems = problems


class OutputError(OSError):
    """An output path that cannot be written (checked up front, or failing while written: a full
    disk, a read-only folder, /proc); ``problems`` holds its one line, naming the user's path and
    the reason (never a temporary file's). An OSError, so code that catches those still does."""

    def __init__(self, line: str):
        super().__init__(line)
        self.problems = [clip(line, MAX_LINE_CHARS)]

    def __str__(self) -> str:
        return self.problems[0]
