"""The facts of every control law, as a pure table: the one answer to "what is this law?".

Lowest layer beside params (imports nothing of handeye_core, and never numba): loading a preset,
checking a tune or a sweep and building a dashboard ask these facts without compiling a law. The
compiled laws (controllers/) are built from this table, so a kind, its kernel id and its flags
are written once, here.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass


@dataclass(frozen=True)
class LawFacts:
    """What callers need to know of one law, without its compiled code."""

    kind: str  # the controller.kind value
    law_id: int  # what the kernel dispatches on (its place in LAWS)
    table: str  # the preset table of its parameters ("controller" for adrc's x and y)
    label: str  # a few words for people: "adrc (eq. 12)"
    axis_gains: bool = False  # it reads controller.x / controller.y (GAIN_NAMES): what tune varies
    requires_gains: bool = False  # a preset file must spell out every ADRC gain of both axes
    calibration: bool = False  # it reads a camera calibration (controller.<kind>.calibration)
    # Its command needs nothing but the measured and target image positions (no camera model, no
    # hand position), so it runs outside the simulator: handeye_core.Controller, export --lang c.
    image_only: bool = False

    @property
    def tunable(self) -> bool:
        """`tune` can vary its gains (tune varies the axis gains, GAIN_NAMES of x and y)."""
        return self.axis_gains


LAWS: tuple[LawFacts, ...] = (
    LawFacts("adrc", 0, "controller", "adrc (eq. 12)", axis_gains=True, requires_gains=True,
             image_only=True),
    LawFacts("ibvs", 1, "controller.ibvs", "ibvs (calibrated)", calibration=True),
    LawFacts("broyden", 2, "controller.broyden", "broyden (uncalibrated IBVS)"),
    LawFacts("ladrc", 3, "controller.ladrc", "ladrc (linear ADRC)", image_only=True),
)
assert [law.law_id for law in LAWS] == list(range(len(LAWS))), "law ids are the table order"

#: Every controller.kind, in registry order: the one list the schema and the laws derive from.
KINDS: tuple[str, ...] = tuple(law.kind for law in LAWS)
FACTS: dict[str, LawFacts] = {law.kind: law for law in LAWS}
#: The kinds whose axis gains (controller.x / controller.y) exist, in registry order.
AXIS_GAIN_KINDS: tuple[str, ...] = tuple(law.kind for law in LAWS if law.axis_gains)
#: The kinds that run on image positions alone (the step API, the C export), in registry order.
IMAGE_ONLY_KINDS: tuple[str, ...] = tuple(law.kind for law in LAWS if law.image_only)


def one_of(labels: Sequence[str]) -> str:
    """``a, b, c or d``: a list of choices in words (the kinds, in a field's description)."""
    return ", ".join(labels[:-1]) + " or " + labels[-1] if len(labels) > 1 else "".join(labels)


def facts(kind: str) -> LawFacts:
    """The facts of the law a controller.kind names (KeyError for an unknown kind)."""
    return FACTS[kind]


def axis_gains_refusal(kind: str, what: str, source: str = "") -> str | None:
    """The one line refusing ``what`` (a job over the axis gains: tune, a sweep of controller.x/y)
    for a law without axis gains, or None when ``kind`` has them. ``source`` names the preset."""
    if FACTS[kind].axis_gains:
        return None
    prefix = f"{source}: " if source else ""
    names = " or ".join(k.upper() for k in AXIS_GAIN_KINDS)
    return (f"{prefix}controller.kind: {what} needs an {names} preset (the laws with axis gains "
            f"controller.x / controller.y; got {kind!r})")
