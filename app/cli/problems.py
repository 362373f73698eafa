"""Problems in the command line's words: a core :class:`~handeye_core.errors.Problem` names its
flag ("--yaw -40:40:0: ..."), and a size limit says the flag that allows more ("raise it with
--max-steps 60000000000 if you mean it" when the job's size is known, else "or pass --max-runs
N"). A problem that is a line already is shown as it is."""

from __future__ import annotations

from collections.abc import Iterable
from typing import TYPE_CHECKING

from handeye_core.errors import Problem

if TYPE_CHECKING:  # tune imports the optimisers: not at every command's start
    from handeye_core.tune import HardLimits


def cli_line(problem: str | Problem) -> str:
    """One problem as the command line says it (one line)."""
    if isinstance(problem, str):
        return problem
    if problem.allow and problem.need:
        more = f"; raise it with {problem.allow} {problem.need} if you mean it"
    else:
        more = f", or pass {problem.allow} N" if problem.allow else ""
    return problem.line(problem.flag or problem.field, more)


def cli_lines(exc: Exception) -> list[str]:
    """The problems of a refusal (PresetError, UsageError, OutputError) as the command line says
    them: ``exc.found`` when it has it (a PresetError), else its lines."""
    found: Iterable[str | Problem] = getattr(exc, "found", None) or getattr(exc, "problems")
    return [cli_line(p) for p in found]


def cli_infeasible_line(line: str, limits: HardLimits) -> str:
    """A tune that met no hard limit (handeye_core.tune.TuneInfeasible's ``line``), with the
    flags that relax it: ``limits`` (tune.HardLimits) gives the values they have now."""
    relax = []
    if limits.max_speed_mm_s is not None:
        relax.append(f"--max-speed-mm-s {limits.max_speed_mm_s:g}")
    if limits.fov_half_px is not None:
        relax.append(f"--fov-margin-px {limits.fov_margin_px:g}")
    what = f"relax {' or '.join(relax)}, widen" if relax else "widen"
    return f"{line}; {what} --range, or raise --budget-s; nothing written"
