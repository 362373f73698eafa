"""The parameters a control law reads from a preset, named from the pydantic models; their digest.

A law (laws/<kind>.py) names its preset table (``Law.table``: "controller" for the ADRC's
x and y, "controller.ladrc" for the LADRC) and its parameter model (``Law.model``). The
fields it reads are the leaves of that model (laws.field_names), so a gain added to a model is a
field here without anything else being edited. What runs outside the
simulator (handeye_core.controller, the C export) names, checks and digests the gains through this
module.
"""

from __future__ import annotations

import hashlib
import json
from typing import Any

from pydantic import BaseModel

from .controllers import Law, controller_for
from .laws import field_names
from .params import Preset


def _model_at(path: str) -> type[BaseModel]:
    """The pydantic model of a dotted table path of a preset ("controller.ladrc")."""
    model: type[BaseModel] = Preset
    for part in path.split("."):
        model = model.model_fields[part].annotation  # type: ignore[assignment]
    return model


def law_fields(law: Law) -> list[str]:
    """The dotted names, relative to ``law.table``, of every parameter field the law has: the
    leaves of its model (LADRC: discretisation, feedforward, x.omega_o, ...), under each axis
    table for the law with axis gains (ADRC: x.r, ..., y.j_hat); laws.field_names."""
    return list(field_names(law.kind))


def field_model(law: Law, name: str) -> type[BaseModel]:
    """The pydantic model holding the law's field ``name`` (dotted, relative to its table)."""
    return _model_at(".".join([law.table, *name.split(".")[:-1]]))


def field_value(preset: Preset, law: Law, name: str) -> Any:
    """The value of the law's field ``name`` (dotted, relative to its table) in ``preset``."""
    value: Any = preset
    for part in f"{law.table}.{name}".split("."):
        value = getattr(value, part)
    return value


def law_table(preset: Preset) -> dict[str, Any]:
    """What the preset's law reads: kind, substeps, the frame period (s) and every field of its
    table (dotted names), in a fixed order."""
    law = controller_for(preset.controller.kind)
    out: dict[str, Any] = {"kind": law.kind, "substeps": preset.controller.substeps,
                           "frame_dt_s": preset.frame_dt_s}
    for name in law_fields(law):
        out[f"{law.table}.{name}"] = field_value(preset, law, name)
    return out


def digest(preset: Preset) -> str:
    """A short digest of :func:`law_table`: the same gains, substeps and frame period give the
    same digest, whatever else of the preset differs (sha256 of its canonical JSON, 16 hex)."""
    text = json.dumps(law_table(preset), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]
