"""Preset TOML in and out: validate raw data, parse text or bytes, read a file, dump text.

A preset file is the TOML form of :class:`handeye_core.params.Preset`; every problem is reported
as one line through :class:`~handeye_core.errors.PresetError` (see problems.py), and a document is
checked against the bounds (bounds.py) before it is parsed.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import tomli_w
from pydantic import ValidationError

from ..errors import PresetError
from ..files import read_regular_bytes
from ..params import Preset
from .bounds import MAX_NESTING, check_size, data_depth, parse_toml, too_deep
from .overrides import apply_overrides
from .problems import format_validation_error, missing_problems, pop_unknown


def preset_from_dict(data: Mapping[str, Any], source: str = "<preset>",
                     overrides: Mapping[str, Any] | None = None) -> Preset:
    """Validate raw TOML data (plus overrides) into a Preset, or raise PresetError.

    A preset file must hold the tables of REQUIRED_TABLES and every ADRC gain of both axes, so a
    typo never silently falls back to a default; every unknown key is named with a suggestion.
    """
    if data_depth(data) > MAX_NESTING:
        raise too_deep(source)
    raw = apply_overrides(dict(data), overrides or {}, source)
    unknown, unnamed = pop_unknown(raw, source)
    problems = unknown + missing_problems(raw, source)
    try:
        preset = Preset.model_validate(raw)
    except ValidationError as exc:
        problems += format_validation_error(exc, source)
    if problems or unnamed:
        raise PresetError(problems, more=unnamed)
    return preset


def loads(text: str, source: str = "<preset>", overrides: Mapping[str, Any] | None = None) -> Preset:
    """Parse and validate preset TOML text (size and nesting are checked first: parse_toml)."""
    return preset_from_dict(parse_toml(text, source), source, overrides)


def loads_bytes(content: bytes, source: str = "<preset>",
                overrides: Mapping[str, Any] | None = None) -> Preset:
    """Validate the bytes of an uploaded or read preset: size first, then UTF-8, nesting, TOML."""
    return preset_from_dict(parse_toml(content, source), source, overrides)


def read_preset_bytes(path: str | Path) -> bytes:
    """The bytes of a preset file: only a regular file of at most MAX_BYTES, never blocking
    (see files.read_regular_bytes)."""
    return read_regular_bytes(path, check_size)


def load(path: str | Path, overrides: Mapping[str, Any] | None = None) -> Preset:
    """Read and validate a preset file (a regular file only; see read_preset_bytes)."""
    return loads_bytes(read_preset_bytes(path), str(path), overrides)


def to_dict(preset: Preset) -> dict[str, Any]:
    """The TOML-ready form of a preset (tuples as lists, unset optional keys left out)."""
    return preset.model_dump(mode="json", exclude_none=True)


HEADER = ("# handeye preset. Reference: docs/preset-reference.md; JSON Schema: "
          "`handeye-dashboard schema`.\n")


def dumps(preset: Preset, expect_comment: str = "") -> str:
    """The TOML text of a preset; loads(dumps(p)) == p.

    ``expect_comment`` (lines without the ``#``) is written just above the [expect] table, which
    comes last; tomli-w writes no comments, so the text is assembled here.
    """
    data = to_dict(preset)
    expect = data.pop("expect", None)
    text = HEADER + tomli_w.dumps(data)
    if expect is not None:
        note = "".join(f"# {line}".rstrip() + "\n" for line in expect_comment.splitlines())
        text += "\n" + note + tomli_w.dumps({"expect": expect})
    return text
