"""Rewrite the generated sections of README.md (between their begin/end markers).

`python -m devtools.readme_sections` refreshes the preset reference from the models; the test
tests/test_reference.py fails when the README is out of date.
"""

from __future__ import annotations

from pathlib import Path

from devtools.reference import BEGIN, END, markdown_reference

README = Path(__file__).resolve().parent.parent / "README.md"


def replace_between(text: str, begin: str, end: str, body: str) -> str:
    """text with what stands between the markers begin and end replaced by body."""
    head, _, rest = text.partition(begin)
    _, _, tail = rest.partition(end)
    return f"{head}{begin}\n{body}{end}{tail}"


def main() -> None:
    text = README.read_text(encoding="utf-8")
    README.write_text(replace_between(text, BEGIN, END, markdown_reference()), encoding="utf-8")


if __name__ == "__main__":
    main()
