"""The generated sections of the docs pages: each page's text between its begin/end markers.

`python -m devtools.docs_sections` rewrites them from the models; `stale_pages()` names the pages
whose text is out of date, which tests/test_reference.py and the MkDocs hook
(devtools/mkdocs_hooks.py, so `mkdocs build --strict` fails too) both check.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from devtools.reference import BEGIN, END, markdown_reference

DOCS = Path(__file__).resolve().parent.parent / "docs"

#: page (relative to docs/) -> (begin marker, end marker, the function making the text)
GENERATED: dict[str, tuple[str, str, Callable[[], str]]] = {
    "preset-reference.md": (BEGIN, END, markdown_reference),
}

COMMAND = "python -m devtools.docs_sections"


def replace_between(text: str, begin: str, end: str, body: str) -> str:
    """text with what stands between the markers begin and end replaced by body."""
    head, _, rest = text.partition(begin)
    _, _, tail = rest.partition(end)
    return f"{head}{begin}\n{body}{end}{tail}"


def between(text: str, begin: str, end: str) -> str | None:
    """What stands between the markers (stripped), or None when a marker is missing."""
    if begin not in text or end not in text.partition(begin)[2]:
        return None
    return text.partition(begin)[2].partition(end)[0].strip()


def stale_pages(docs: Path = DOCS) -> list[str]:
    """The generated pages of the folder docs whose text differs from what the models give now
    (or that lack their markers), as paths relative to docs."""
    stale = []
    for page, (begin, end, make) in GENERATED.items():
        path = docs / page
        text = path.read_text(encoding="utf-8") if path.is_file() else ""
        if between(text, begin, end) != make().strip():
            stale.append(page)
    return stale


def main() -> None:
    for page, (begin, end, make) in GENERATED.items():
        path = DOCS / page
        text = path.read_text(encoding="utf-8")
        if between(text, begin, end) is None:
            raise SystemExit(f"docs/{page}: the markers {begin} / {end} are missing")
        path.write_text(replace_between(text, begin, end, make()), encoding="utf-8")
        print(f"wrote docs/{page}")


if __name__ == "__main__":
    main()
