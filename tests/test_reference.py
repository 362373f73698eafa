"""The docs' preset reference page is the one generated from the models."""

from __future__ import annotations

from devtools.docs_sections import COMMAND, DOCS, GENERATED, between, stale_pages
from devtools.reference import BEGIN, END, markdown_reference
from handeye_core.params import GAIN_NAMES


def test_preset_reference_page_is_current():
    text = (DOCS / "preset-reference.md").read_text(encoding="utf-8")
    assert between(text, BEGIN, END) == markdown_reference().strip(), f"run: {COMMAND}"
    assert stale_pages() == [], f"run: {COMMAND}"


def test_a_changed_or_unmarked_page_is_named_stale(tmp_path):
    page = "preset-reference.md"
    text = (DOCS / page).read_text(encoding="utf-8")
    (tmp_path / page).write_text(text.replace("| `controller.x.k0` |", "| `controller.x.kO` |"), encoding="utf-8")
    assert stale_pages(tmp_path) == [page]
    (tmp_path / page).write_text(text.replace(BEGIN, ""), encoding="utf-8")
    assert stale_pages(tmp_path) == [page]
    (tmp_path / page).unlink()
    assert stale_pages(tmp_path) == list(GENERATED)


def test_reference_lists_every_gain_with_unit_and_range():
    table = markdown_reference()
    for axis in "xy":
        for name in GAIN_NAMES:
            assert f"| `controller.{axis}.{name}` |" in table
    assert "| `controller.x.delta0` | px | > 0, <= 1e+06 | 0.1 |" in table


def test_every_row_of_the_reference_has_five_cells():
    """A bare | inside a meaning (as in |error|) would split its cell and shift the columns."""
    for row in markdown_reference().splitlines():
        cells = row.replace("\\|", "").strip().strip("|").split("|")
        assert len(cells) == 5, row
