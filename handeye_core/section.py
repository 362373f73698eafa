"""The base of every preset model: a field with its meaning, unit and dashboard range
(:func:`param`), the strict section (:class:`Section`) and the reader of a field's facts
(:func:`field_info`). handeye_core.params builds every section of a preset on these.
"""

from __future__ import annotations

import functools
import typing
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationInfo, field_validator


#: Bounds that keep a law's arithmetic finite: an accepted gain never overflows where it is packed,
#: and its products stay far below the largest double: ω_o² <= 1e12, and fal's linear-zone slope
#: δ^(α-1) <= 1 / DELTA_MIN = 1e9 for every α in (0, 1] (the product that overflowed with δ alone
#: bounded below by 0).
GAIN_MAX = 1e6  # the largest rate, gain or zone width: r, b1, b2, k0, δ, ω_o, ω_c
DELTA_MIN = 1e-9  # px: the narrowest fal linear zone
JACOBIAN_MAX = 1e3  # px/mm: the largest |Ĵ| or |b0|


def param(
    default: Any,
    meaning: str,
    unit: str = "",
    *,
    ui: tuple[float, float, float] | None = None,
    log: bool = False,
    **constraints: Any,
) -> Any:
    """A model field with its meaning, unit and dashboard range in one place.

    ``ui`` is (min, max, step) for the dashboard control; ``log`` marks gains that span decades
    (the dashboard then offers a logarithmic slider beside the exact number box).
    """
    extra: dict[str, Any] = {"unit": unit}
    if ui is not None:
        extra["ui"] = {"min": ui[0], "max": ui[1], "step": ui[2], "log": log}
    description = f"{meaning} [{unit}]" if unit else meaning
    return Field(default, description=description, json_schema_extra=extra, **constraints)


def nonzero(why: str) -> Any:
    """A field validator refusing 0 for a value the law divides by."""

    def check(cls: type, value: float) -> float:
        if value == 0.0:
            raise ValueError(f"must not be 0 ({why})")
        return value

    return classmethod(check)


class Section(BaseModel):
    """Base of every preset section: unknown keys are errors, numbers must be finite."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False, validate_default=True)

    @field_validator("*", mode="before")
    @classmethod
    def _booleans_are_not_numbers(cls, value: Any, info: ValidationInfo) -> Any:
        # pydantic's lax mode reads true as 1 for int and float fields; a TOML `k0 = true` or
        # `--set controller.x.k0=true` is a mistake, never a number. Strict mode would also refuse
        # 2.0 for an int field, which GUI number boxes send, so only booleans are made strict.
        # The cheap test first: this runs for every field of every validation.
        if value is not True and value is not False and not (
                type(value) in (list, tuple) and any(type(v) is bool for v in value)):
            return value
        annotation = cls.model_fields[info.field_name].annotation if info.field_name else None
        if _admits(annotation, (int, float)) and not _admits(annotation, (bool,)):
            raise ValueError("must be a number, not true or false")
        return value


@functools.cache
def _admits(annotation: Any, types: tuple[type, ...]) -> bool:
    """True when a field's type holds one of ``types`` anywhere (float | None, tuple[int, int])."""
    if annotation in types:
        return True
    if typing.get_origin(annotation) is Literal:
        return any(type(arg) in types for arg in typing.get_args(annotation))
    return any(_admits(arg, types) for arg in typing.get_args(annotation) if arg is not Ellipsis)


def field_info(model: type[BaseModel], name: str) -> dict[str, Any]:
    """Meaning, unit, bounds and dashboard range of one field, for GUIs and docs."""
    info = model.model_fields[name]
    extra = info.json_schema_extra if isinstance(info.json_schema_extra, dict) else {}
    bounds: dict[str, float] = {}
    for meta in info.metadata:
        for key in ("gt", "ge", "lt", "le"):
            if getattr(meta, key, None) is not None:
                bounds[key] = getattr(meta, key)
    return {
        "name": name,
        "description": info.description or "",
        "unit": extra.get("unit", ""),
        "ui": extra.get("ui"),
        "default": info.default,
        **bounds,
    }
