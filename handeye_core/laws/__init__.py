"""The facts of every control law, as a pure table: the one answer to "what is this law?".

The lowest layer, below params (it imports nothing of handeye_core but the pure lawkit, section
and camera_params, and never numba): loading a preset, checking a tune or a sweep and building a
dashboard ask these facts without compiling a law. The compiled laws (controllers/) are built from
this table, so a kind, its kernel id and its flags are written once, in the law's module.

Every law is a module of this package (``laws/<kind>.py``: adrc, ibvs, broyden, ladrc, pid), found
at import, with everything of its own in that one file: its ``FACTS`` (lawkit.LawFacts), parameter
``MODEL``, ``STATE``, ``TRACE``, ``pack``, marked ``reset`` and ``update``, and its C template ``C``
(None: not exported), pure at import (lawkit.py says how its code is compiled). The built-in laws
write their law ids (0 to 3), a new one -1: it comes after them, in name order. params builds a
preset table for each model (controller.<kind>; the law with axis gains, the ADRC, controller.x
and controller.y), controllers/ compiles them.
"""

from __future__ import annotations

import importlib
import pkgutil
from collections.abc import Sequence
from dataclasses import replace
from types import ModuleType

from ..lawkit import LawFacts


def _law_modules() -> tuple[ModuleType, ...]:
    """Every law module of this package (a name starting with _ is no law): those that write
    their law id first, in its order, then the others in name order."""
    names = sorted(m.name for m in pkgutil.iter_modules(__path__) if not m.name.startswith("_"))
    found = [importlib.import_module(f"{__name__}.{name}") for name in names]
    fixed = sorted((m for m in found if m.FACTS.law_id >= 0), key=lambda m: m.FACTS.law_id)
    assert [m.FACTS.law_id for m in fixed] == list(range(len(fixed))), \
        "the law ids the modules write are 0, 1, ... without a gap"
    return (*fixed, *(m for m in found if m.FACTS.law_id < 0))


def _table(facts: LawFacts) -> str:
    """The preset table a law's parameters are: controller.<kind>, or "controller" (its tables
    controller.x and controller.y) for the law with axis gains."""
    return "controller" if facts.axis_gains else f"controller.{facts.kind}"


#: Every law, a module each, by kind, in the order of their ids.
MODULES: dict[str, ModuleType] = {m.FACTS.kind: m for m in _law_modules()}
assert all(m.FACTS.table == _table(m.FACTS) for m in MODULES.values()), \
    "a law module's parameters are the table controller.<kind> (controller.x / .y: axis gains)"
LAWS: tuple[LawFacts, ...] = tuple(replace(m.FACTS, law_id=i)
                                   for i, m in enumerate(MODULES.values()))
assert [law.law_id for law in LAWS] == list(range(len(LAWS))), "law ids are the table order"

#: Every controller.kind, in registry order: the one list the schema and the laws derive from.
KINDS: tuple[str, ...] = tuple(law.kind for law in LAWS)
FACTS: dict[str, LawFacts] = {law.kind: law for law in LAWS}
#: The kinds whose axis gains (controller.x / controller.y) exist, in registry order.
AXIS_GAIN_KINDS: tuple[str, ...] = tuple(law.kind for law in LAWS if law.axis_gains)
assert len(AXIS_GAIN_KINDS) <= 1, "controller.x / controller.y hold one law's axis gains"
#: The kinds that run on image positions alone (the step API, the C export), in registry order.
IMAGE_ONLY_KINDS: tuple[str, ...] = tuple(law.kind for law in LAWS if law.image_only)


def model(kind: str) -> type:
    """The parameter model of a law: its table's, or one axis table's (the law with axis gains)."""
    return MODULES[kind].MODEL


def field_names(kind: str) -> tuple[str, ...]:
    """Every parameter field of a law, dotted relative to its table (ADRC: x.r, ..., y.j_hat;
    LADRC: discretisation, feedforward, x.omega_o, ...), in the model's order."""
    leaves = _leaves(model(kind))
    if FACTS[kind].axis_gains:
        return tuple(f"{axis}.{leaf}" for axis in ("x", "y") for leaf in leaves)
    return leaves


def _leaves(m: type, prefix: str = "") -> tuple[str, ...]:
    out: list[str] = []
    for name, info in m.model_fields.items():
        sub = info.annotation
        if isinstance(sub, type) and hasattr(sub, "model_fields"):
            out += _leaves(sub, f"{prefix}{name}.")
        else:
            out.append(prefix + name)
    return tuple(out)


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
