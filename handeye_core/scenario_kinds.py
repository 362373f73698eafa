"""The facts of every scenario kind, as a pure table: the one answer to "what is this target?".

Lowest layer beside laws.py (imports nothing of handeye_core, and never numba). The schema's
``scenario.kind`` (params.SCENARIO_KINDS), the kernel's ids (kernel.SCEN_<KIND>) and the packing
of a kind's floats (scenarios.py) are derived from this table, and every rule that depends on
what a kind does asks its facts here, never its name: an unknown kind is an error
(:func:`facts`), never a silent default.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class ScenarioFacts:
    """What callers need to know of one target trajectory."""

    kind: str  # the scenario.kind value, and the name of its table in ScenarioParams
    scen_id: int  # what the kernel dispatches on (its place in SCENARIOS)
    label: str  # a few words for people
    # Still targets that jump at the times of its table's waypoints: the view rule samples the
    # target at every waypoint, and the paper's Fig. 5 (the samples of a step task) is drawn.
    waypoints: bool = False
    # It may stop on reaching its last target (scenario.steps.reach_px > 0): the kernel's reach
    # rule and the step task's catch-up rule (metrics.step_rule).
    reaches: bool = False


SCENARIOS: tuple[ScenarioFacts, ...] = (
    ScenarioFacts("circle", 0, "circle (paper eq. 14)"),
    ScenarioFacts("steps", 1, "step task", waypoints=True, reaches=True),
    ScenarioFacts("figure8", 2, "figure eight"),
    ScenarioFacts("square", 3, "square"),
    ScenarioFacts("sine", 4, "sine on one axis"),
)
assert [s.scen_id for s in SCENARIOS] == list(range(len(SCENARIOS))), "ids are the table order"

#: Every scenario.kind, in table order: the one list the schema and the kernel derive from.
KINDS: tuple[str, ...] = tuple(s.kind for s in SCENARIOS)
FACTS: dict[str, ScenarioFacts] = {s.kind: s for s in SCENARIOS}


def facts(kind: str) -> ScenarioFacts:
    """The facts of the scenario ``kind`` names (ValueError naming the kinds for an unknown one)."""
    try:
        return FACTS[kind]
    except (KeyError, TypeError):
        raise ValueError(f"scenario.kind: unknown kind {kind!r} (one of "
                         f"{', '.join(KINDS)})") from None
