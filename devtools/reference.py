"""The preset reference table (docs/preset-reference.md), generated from the pydantic models.

`python -m devtools.reference` prints it; `python -m devtools.docs_sections` writes it into the page,
and tests/test_reference.py and `mkdocs build --strict` check the page holds the current text
between the markers, so the documentation can never drift from the models.
"""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel

from handeye_core.params import Preset, field_info

BEGIN, END = "<!-- preset-reference:begin -->", "<!-- preset-reference:end -->"


def _range(info: dict[str, Any]) -> str:
    parts = []
    if "gt" in info:
        parts.append(f"> {info['gt']:g}")
    if "ge" in info:
        parts.append(f">= {info['ge']:g}")
    if "lt" in info:
        parts.append(f"< {info['lt']:g}")
    if "le" in info:
        parts.append(f"<= {info['le']:g}")
    return ", ".join(parts)


def _default(value: Any) -> str:
    if isinstance(value, BaseModel) or callable(value):
        return ""
    if isinstance(value, tuple):
        return "[" + ", ".join(_default(v) for v in value) + "]"
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, bool):
        return str(value).lower()
    return "(unset)" if value is None else str(value)


def _cell(text: str) -> str:
    """text safe inside a Markdown table cell (a bare | would end the cell, as in |error|; a * could
    start an emphasis, as in dp*/dt)."""
    return text.replace("|", "\\|").replace("*", "\\*")


def _rows(model: type[BaseModel], prefix: str) -> list[str]:
    rows = []
    for name, field in model.model_fields.items():
        key = f"{prefix}{name}"
        annotation = field.annotation
        if isinstance(annotation, type) and issubclass(annotation, BaseModel):
            rows += _rows(annotation, f"{key}.")
            continue
        if key.endswith("waypoints"):
            rows.append(f"| `{key}` | | | array of tables `t_s, x_px, y_px` | {_cell(field.description or '')} |")
            continue
        info = field_info(model, name)
        meaning = info["description"].removesuffix(f" [{info['unit']}]") if info["unit"] else info["description"]
        unit = info["unit"] if info["unit"] not in ("", "1") else ""
        rows.append(f"| `{key}` | {unit} | {_range(info)} | {_default(info['default'])} | {_cell(meaning)} |")
    return rows


def markdown_reference() -> str:
    """Every preset key as a Markdown table: key, unit, valid range, default, meaning."""
    lines = ["| key | unit | range | default | meaning |", "|---|---|---|---|---|"]
    return "\n".join(lines + _rows(Preset, "")) + "\n"


if __name__ == "__main__":
    print(markdown_reference(), end="")
