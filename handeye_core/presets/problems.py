"""Problem lines of a preset: pydantic errors, unknown keys and missing tables, in plain words.

Every problem is one line ``<source>: <dotted.key>: <rule> (got <value>)``; an unknown key is named
with the closest known name (``controller.x.kO: unknown key (did you mean k0?)``). The known names
come from the pydantic models (params.py), never typed twice; the law facts from the pure registry
table (laws.py), so nothing here compiles a law.
"""

from __future__ import annotations

import difflib
import functools
import json
import re
import typing
from collections.abc import Iterable, Iterator, Mapping
from typing import Any

from pydantic import BaseModel, ValidationError

from ..errors import MAX_PROBLEMS, MAX_VALUE_CHARS, clip
from ..laws import FACTS
from ..laws import model as law_model
from ..params import ControllerParams, Preset


def _number(x: Any) -> str:
    return f"{x:g}" if isinstance(x, float) else str(x)


def _rule(error: Mapping[str, Any]) -> str:
    """Turn one pydantic error into the rule it broke, in plain words."""
    kind, ctx = error["type"], error.get("ctx") or {}
    rules = {
        "greater_than": lambda: f"must be > {_number(ctx.get('gt'))}",
        "greater_than_equal": lambda: f"must be >= {_number(ctx.get('ge'))}",
        "less_than": lambda: f"must be < {_number(ctx.get('lt'))}",
        "less_than_equal": lambda: f"must be <= {_number(ctx.get('le'))}",
        "finite_number": lambda: "must be a finite number",
        "extra_forbidden": lambda: "unknown key",
        "missing": lambda: "missing",
        "float_type": lambda: "must be a number",
        "float_parsing": lambda: "must be a number",
        "int_type": lambda: "must be a whole number",
        "int_parsing": lambda: "must be a whole number",
        "int_from_float": lambda: "must be a whole number",
        "bool_type": lambda: "must be true or false",
        "bool_parsing": lambda: "must be true or false",
        "string_type": lambda: "must be a string",
        "literal_error": lambda: f"must be one of {ctx.get('expected')}",
        "tuple_type": lambda: "must be a list",
        "too_short": lambda: f"must have at least {ctx.get('min_length')} entries",
        "too_long": lambda: f"must have at most {ctx.get('max_length')} entries",
        "model_type": lambda: "must be a table",
        "model_attributes_type": lambda: "must be a table",
        "dict_type": lambda: "must be a table",
    }
    if kind in rules:
        return rules[kind]()
    if kind == "value_error":
        return str(ctx.get("error", error["msg"]))
    return error["msg"]


def _format_value(value: Any) -> str:
    """A value as the user wrote it (TOML spelling of booleans), cut to MAX_VALUE_CHARS."""
    if isinstance(value, dict):
        return "a table"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        shown = []
        for item in value:  # stop early: a 30 000-entry list is never rendered whole
            shown.append(_format_value(item))
            if sum(len(t) + 2 for t in shown) > MAX_VALUE_CHARS:
                break
        return clip("[" + ", ".join(shown) + ("" if len(shown) == len(value) else ", ...") + "]")
    return clip(repr(value) if isinstance(value, str) else str(value))


_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


def _dotted(loc: Iterable[Any]) -> str:
    """A location as a TOML dotted key: bare parts as they are, any other part quoted."""
    return ".".join(clip(str(part) if _BARE_KEY.match(str(part)) else json.dumps(str(part)))
                    for part in loc)


def format_validation_error(exc: ValidationError, source: str) -> list[str]:
    """One line per problem: ``source: dotted.key: rule (got value)``."""
    lines = []
    for error in exc.errors():
        loc = _dotted(error["loc"])
        rule = _rule(error)
        # A rule that spans keys names its key in its message ("camera.frame_period_s: ...").
        if ": " in rule and rule.split(": ", 1)[0].replace(".", "").replace("_", "").isalnum():
            key, rule = rule.split(": ", 1)
            loc = f"{loc}.{key}" if loc and not key.startswith(loc) and "." not in key else key
        text = f"{source}: {loc or '(preset)'}: {rule}"
        shown = "(got" in rule or error["type"] in ("missing", "extra_forbidden") \
            or isinstance(error.get("input"), dict) or "input" not in error
        if not shown:
            text += f" (got {_format_value(error['input'])})"
        lines.append(text)
    return lines


#: Tables a preset file must have (the rest default to the paper's section 4.1).
REQUIRED_TABLES = ("controller", "scenario", "noise", "sim")


def missing_problems(data: Mapping[str, Any], source: str) -> list[str]:
    """Required tables and, for a law that requires them (ADRC), every gain of both axes."""
    problems = [f"{source}: {name}: missing section" for name in REQUIRED_TABLES
                if not isinstance(data.get(name), dict)]
    controller = data.get("controller")
    default_kind = ControllerParams.model_fields["kind"].default
    law = FACTS.get(controller.get("kind", default_kind)) if isinstance(controller, dict) \
        else None
    if law is not None and law.requires_gains:
        for axis in ("x", "y"):
            gains = controller.get(axis)
            if not isinstance(gains, dict):
                problems.append(f"{source}: controller.{axis}: missing section")
                continue
            problems += [f"{source}: controller.{axis}.{name}: missing"
                         for name in law_model(law.kind).model_fields if name not in gains]
    return problems


# -- unknown keys ---------------------------------------------------------------------------------
@functools.cache
def _children(model: type[BaseModel]) -> dict[str, tuple[str, type[BaseModel]] | None]:
    """Per field of ``model``: ("table", M) or ("list", M) when it holds sub-models, else None.

    Derived from the pydantic annotations (``AxisGains``, ``tuple[Waypoint, ...]``,
    ``TuneProvenance | None``), so the known names are never typed twice.
    """
    out: dict[str, tuple[str, type[BaseModel]] | None] = {}
    for name, info in model.model_fields.items():
        out[name] = None
        ann = info.annotation
        if isinstance(ann, type) and issubclass(ann, BaseModel):
            out[name] = ("table", ann)
            continue
        args = [a for a in typing.get_args(ann) if a is not type(None) and a is not Ellipsis]
        if len(args) == 1 and isinstance(args[0], type) and issubclass(args[0], BaseModel):
            out[name] = ("list" if typing.get_origin(ann) is tuple else "table", args[0])
    return out


def suggest(name: str, known: Iterable[str]) -> str | None:
    """The known name closest to a mistyped ``name`` (difflib), or None when none is close."""
    lowered = {k.lower(): k for k in known}
    match = difflib.get_close_matches(name.lower(), list(lowered), n=1, cutoff=0.5)
    return lowered[match[0]] if match else None


def _unknown_keys(data: Mapping[str, Any]) -> Iterator[tuple[tuple[Any, ...], bool]]:
    """(location, is a table) of every key the models do not know, in document order."""
    stack: list[Iterator[tuple[tuple[Any, ...], Any, type[BaseModel]]]] = [
        iter([((), data, Preset)])]
    while stack:  # no recursion: the depth of data is bounded, but explicit is cheaper
        item = next(stack[-1], None)
        if item is None:
            stack.pop()
            continue
        loc, node, model = item
        children = _children(model)
        subs = []
        for key, value in node.items():
            if key not in children:
                yield (*loc, key), isinstance(value, dict)
                continue
            child = children[key]
            if child is None:
                continue
            kind, sub = child
            if kind == "table" and isinstance(value, dict):
                subs.append(((*loc, key), value, sub))
            elif kind == "list" and isinstance(value, list):
                subs += [((*loc, key, i), v, sub) for i, v in enumerate(value) if isinstance(v, dict)]
        stack.append(iter(subs))


def _model_at(loc: tuple[Any, ...]) -> type[BaseModel]:
    """The model of the table at a location that _unknown_keys walked through."""
    model: type[BaseModel] = Preset
    for part in loc:
        if not isinstance(part, int):
            model = _children(model)[part][1]  # type: ignore[index]
    return model


def pop_unknown(raw: dict[str, Any], source: str) -> tuple[list[str], int]:
    """Remove the unknown keys from ``raw``; (the first ones' problem lines, how many more)."""
    found = list(_unknown_keys(raw))
    lines = []
    for loc, is_table in found[:MAX_PROBLEMS]:
        hint = suggest(str(loc[-1]), _children(_model_at(loc[:-1])))
        what = "unknown section" if is_table else "unknown key"
        lines.append(f"{source}: {_dotted(loc)}: {what}" + (f" (did you mean {hint}?)" if hint else ""))
    for loc, _ in found:
        node: Any = raw
        for part in loc[:-1]:
            node = node[part]
        node.pop(loc[-1], None)
    return lines, len(found) - len(lines)
