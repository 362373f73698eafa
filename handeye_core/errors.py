"""The errors of bad input: one readable line per problem, bounded in count and length.

Lowest layer (imports nothing of handeye_core): every module that refuses input raises one of
these, so a caller (command line, dashboard) shows ``exc.problems`` line by line and loses nothing.

A job's argument that is not a preset key (a study's yaw grid, its seeds), and a job over a size
limit, is refused with a :class:`Problem`: what is at fault, its value and the rule, and the
command-line flag that sets it (or that allows more),
so the command line and the dashboard each say it in their own words (app/cli/problems.py,
app/gui/problems.py: the dashboard names its own control of the field). ``exc.problems`` holds
the core's own line of each, naming the field.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

#: Problem lines shown at most; the rest are counted in one "... and N more" line.
MAX_PROBLEMS = 20
#: Longest echoed value (and key part) in a problem line, characters.
MAX_VALUE_CHARS = 80
MAX_LINE_CHARS = 4 * MAX_VALUE_CHARS


def clip(text: str, limit: int = MAX_VALUE_CHARS) -> str:
    """``text`` cut to ``limit`` characters, the cut marked with an ellipsis."""
    return text if len(text) <= limit else text[: limit - 1] + "…"


@dataclass(frozen=True)
class Problem:
    """One refused value, as data: ``field`` (in the core's words: "yaw", "seeds") holds
    ``value`` (as given, "" when the field as a whole is at fault) against ``rule`` (what is wrong,
    or what it must be). ``flag`` is the command-line option that sets the field ("--yaw"), and
    ``allow`` the one that allows more ("--max-runs"), when the rule is a size limit, with
    ``need`` the least value of it that would allow this job ("30000", "" when it goes without);
    ``source`` names the preset or job it is of ("builtin:paper-simulation"), "" when it goes
    without. A job over a size limit is a Problem whose field is the job ("study")."""

    field: str
    value: str
    rule: str
    flag: str = ""
    allow: str = ""
    source: str = ""
    need: str = ""

    def line(self, name: str, more: str = "") -> str:
        """The one line, with the field called ``name`` and ``more`` after the rule."""
        prefix = f"{self.source}: " if self.source else ""
        value = f" {clip(self.value)}" if self.value else ""
        return clip(f"{prefix}{name}{value}: {self.rule}{more}", MAX_LINE_CHARS)

    def __str__(self) -> str:
        return self.line(self.field)


class PresetError(ValueError):
    """A preset that cannot be used; ``problems`` holds one readable line per problem, and
    ``found`` each as it was raised (a line, or a :class:`Problem` for its caller to word).

    At most :data:`MAX_PROBLEMS` lines are kept, then one line "… and N more" (``more`` counts
    problems the caller did not even format); no line is longer than a few hundred characters.
    """

    def __init__(self, problems: Sequence[str | Problem], more: int = 0):
        lines, found = _lines(problems[:MAX_PROBLEMS])
        hidden = len(problems) - len(lines) + more
        if hidden > 0:
            lines.append(f"… and {hidden} more")
            found.append(lines[-1])
        super().__init__("\n".join(lines))
        self.problems = lines
        self.found = found


class SessionError(ValueError):
    """A session that cannot be used; ``problems`` holds one readable line per problem, and
    ``found`` each as it was raised (a line, or a :class:`Problem` for its caller to word: a
    session over the step limit names the flag that allows it only on the command line)."""

    def __init__(self, problems: Sequence[str | Problem]):
        self.problems, self.found = _lines(problems)
        super().__init__("\n".join(self.problems))


def _lines(problems: Sequence[str | Problem]) -> tuple[list[str], list[str | Problem]]:
    """(each problem's line, clipped; each as raised: a Problem kept for its caller to word, a
    line as clipped)."""
    lines = [clip(str(p), MAX_LINE_CHARS) for p in problems]
    return lines, [p if isinstance(p, Problem) else line for p, line in zip(problems, lines)]


class OutputError(OSError):
    """An output path that cannot be written (checked up front, or failing while written: a full
    disk, a read-only folder, /proc); ``problems`` holds its one line, naming the user's path and
    the reason (never a temporary file's). An OSError, so code that catches those still does."""

    def __init__(self, line: str):
        super().__init__(line)
        self.problems = [clip(line, MAX_LINE_CHARS)]

    def __str__(self) -> str:
        return self.problems[0]
