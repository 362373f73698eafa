"""Problems in the dashboard's words: a core :class:`~handeye_core.errors.Problem` is named by
the control of its panel that sets it ("Map yaw deg -40:40:0: ..."), and a size limit points to
the panel's controls that shrink the job and where a larger job can run (the panel says it: the
Robustness study folder, the command line), never to a command-line flag.
A problem that is a line already is shown as it is."""

from __future__ import annotations

from collections.abc import Iterable, Mapping

from handeye_core.errors import PresetError, Problem


def gui_line(problem: str | Problem, controls: Mapping[str, str], elsewhere: str = "") -> str:
    """One problem as a panel says it: ``controls`` maps a Problem's field (or the job, for a
    size limit) to the label of the control that sets it; ``elsewhere`` is what to do instead
    when a job is over a size limit: after "; " when the job's size is known (``need``), else
    after ", or "."""
    if isinstance(problem, str):
        return problem
    more = ""
    if problem.allow and elsewhere:
        more = f"; {elsewhere}" if problem.need else f", or {elsewhere}"
    return problem.line(controls.get(problem.field, problem.field), more)


def gui_lines(exc: PresetError, controls: Mapping[str, str], elsewhere: str = "") -> list[str]:
    """The problems of a refusal as a panel says them (see :func:`gui_line`)."""
    found: Iterable[str | Problem] = getattr(exc, "found", None) or exc.problems
    return [gui_line(p, controls, elsewhere) for p in found]


def worded(exc: PresetError, controls: Mapping[str, str], elsewhere: str = "") -> PresetError:
    """The refusal again, its lines in the panel's words (to raise ``from None``)."""
    return PresetError(gui_lines(exc, controls, elsewhere))
