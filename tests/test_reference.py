"""The README's preset reference is the one generated from the models."""

from __future__ import annotations

from pathlib import Path

from devtools.reference import BEGIN, END, markdown_reference
from handeye_core.params import GAIN_NAMES

README = Path(__file__).resolve().parent.parent / "README.md"


def test_readme_reference_is_current():
    text = README.read_text(encoding="utf-8")
    current = text.split(BEGIN, 1)[1].split(END, 1)[0].strip()
    assert current == markdown_reference().strip(), "run: python -m devtools.readme_sections"


def test_reference_lists_every_gain_with_unit_and_range():
    table = markdown_reference()
    for axis in "xy":
        for name in GAIN_NAMES:
            assert f"| `controller.{axis}.{name}` |" in table
    assert "| `controller.x.delta0` | px | > 0 | 0.1 |" in table
