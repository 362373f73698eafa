"""The facts of every control law, as a pure table: the one answer to "what is this law?".

The lowest layer, below params (it imports nothing of handeye_core but the pure lawkit and its
own law modules, and never numba): loading a preset, checking a tune or a sweep and building a
dashboard ask these facts without compiling a law. The compiled laws (controllers/) are built from this table, so a kind,
its kernel id and its flags are written once, here.

Two kinds of row:
- the four built-in laws (adrc, ibvs, broyden, ladrc), whose parameter models are in params.py
  and whose compiled code is controllers/<kind>.py;
- every module of this package (``laws/<kind>.py``, found at import, in name order): a law with
  everything of its own in that one file (its ``FACTS``, parameter ``MODEL``, ``STATE``,
  ``TRACE``, ``pack``, marked ``reset`` and ``update``, and its C template ``C``), pure at import
  (lawkit.py says how its code is compiled). params.ControllerParams gets a table for each of
  their models, controllers/ compiles them, and their ids follow the built-in ones.
"""

from __future__ import annotations

import importlib
import pkgutil
from collections.abc import Sequence
from dataclasses import replace
from types import ModuleType

from ..lawkit import LawFacts

#: The ADRC gains tune varies when none are given: all 13 of AxisGains (params.GAIN_NAMES), the
#: same on both axes ("Same ADRCs with same control parameters are used in both the x and y
#: directions"); tests/test_laws.py checks them against the model.
_ADRC_TUNE = tuple(f"controller.*.{name}" for name in (
    "r", "alpha0", "delta0", "b1", "alpha1", "delta1", "b2", "alpha2", "delta2", "k0", "alpha",
    "delta", "j_hat"))

_BUILT_IN: tuple[LawFacts, ...] = (
    LawFacts("adrc", 0, "controller", "adrc (eq. 12)", axis_gains=True, requires_gains=True,
             image_only=True, tune=_ADRC_TUNE, jacobian=("x.j_hat", "y.j_hat")),
    LawFacts("ibvs", 1, "controller.ibvs", "ibvs (calibrated)", calibration=True),
    LawFacts("broyden", 2, "controller.broyden", "broyden (uncalibrated IBVS)",
             jacobian=("j0",)),
    LawFacts("ladrc", 3, "controller.ladrc", "ladrc (linear ADRC)", image_only=True,
             jacobian=("x.b0", "y.b0")),
)


def _law_modules() -> tuple[ModuleType, ...]:
    """Every law module of this package, in name order (a name starting with _ is no law)."""
    names = sorted(m.name for m in pkgutil.iter_modules(__path__) if not m.name.startswith("_"))
    return tuple(importlib.import_module(f"{__name__}.{name}") for name in names)


#: The laws written as one module each, by kind.
MODULES: dict[str, ModuleType] = {m.FACTS.kind: m for m in _law_modules()}
assert all(m.FACTS.table == f"controller.{kind}" for kind, m in MODULES.items()), \
    "a law module's parameters are the table controller.<kind>"
LAWS: tuple[LawFacts, ...] = _BUILT_IN + tuple(
    replace(m.FACTS, law_id=len(_BUILT_IN) + i) for i, m in enumerate(MODULES.values()))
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


#: The kinds tune can vary (their facts name the keys to vary), in registry order.
TUNABLE_KINDS: tuple[str, ...] = tuple(law.kind for law in LAWS if law.tunable)


def owner(key: str) -> str | None:
    """The kind of the tunable law whose table holds the dotted ``key`` (controller.x.k0: adrc;
    controller.pid.*.kp: pid), or None for a key of no tunable law's table."""
    parts = key.split(".")
    for law in LAWS:
        if not law.tunable:
            continue
        table = law.table.split(".")
        if law.axis_gains and parts[:1] == ["controller"] and len(parts) > 2 \
                and parts[1] in ("x", "y", "*"):
            return law.kind
        if not law.axis_gains and parts[:len(table)] == table and len(parts) > len(table):
            return law.kind
    return None


def tune_refusal(kind: str, source: str = "") -> str | None:
    """The one line refusing a tune of a law that names no gains to tune, or None."""
    if FACTS[kind].tunable:
        return None
    prefix = f"{source}: " if source else ""
    first, *others = (k.upper() for k in TUNABLE_KINDS)
    also = f"or {', '.join(others)}: " if others else ""
    return (f"{prefix}controller.kind: tune needs an {first} preset ({also}the laws that name "
            f"gains to tune; got {kind!r})")


def gains_refusal(kind: str, key: str, what: str, source: str = "") -> str | None:
    """The one line refusing ``what`` (a sweep of ``key``) when ``key`` is a gain of another
    tunable law than ``kind`` (every run would be the same), or None."""
    other = owner(key)
    if other is None or other == kind:
        return None
    if FACTS[other].axis_gains:
        return axis_gains_refusal(kind, what, source)
    prefix = f"{source}: " if source else ""
    return (f"{prefix}controller.kind: {what} needs a {other.upper()} preset (the law of "
            f"[{FACTS[other].table}]; got {kind!r})")


def axis_gains_refusal(kind: str, what: str, source: str = "") -> str | None:
    """The one line refusing ``what`` (a job over the axis gains: tune, a sweep of controller.x/y)
    for a law without axis gains, or None when ``kind`` has them. ``source`` names the preset."""
    if FACTS[kind].axis_gains:
        return None
    prefix = f"{source}: " if source else ""
    names = " or ".join(k.upper() for k in AXIS_GAIN_KINDS)
    return (f"{prefix}controller.kind: {what} needs an {names} preset (the laws with axis gains "
            f"controller.x / controller.y; got {kind!r})")
