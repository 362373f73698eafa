"""MkDocs hooks (mkdocs.yml `hooks:`): a stale generated page is a build warning, and a link from a
page to a file of the repository outside docs/ is shown as its text.

So `mkdocs build --strict` fails when docs/preset-reference.md no longer matches the models, exactly
as tests/test_reference.py does. A page may link a source file (`[tests/test_layers.py](../tests/
test_layers.py)`), which works where the Markdown is read in the repository; the site holds only
docs/, so there the link becomes its text, and a link to a file that does not exist stays a link
for mkdocs to report.
"""

from __future__ import annotations

import logging
import re
import sys
from pathlib import Path

_ROOT = Path(__file__).resolve().parent.parent
if str(_ROOT) not in sys.path:  # the mkdocs script's sys.path does not hold the checkout
    sys.path.insert(0, str(_ROOT))

from devtools.docs_sections import COMMAND, stale_pages  # noqa: E402

log = logging.getLogger("mkdocs.hooks.generated_pages")

_LINK = re.compile(r"(?<!!)\[([^\]\n]*)\]\(([^)\s#]+)(#[^)\s]*)?\)")


def on_pre_build(config) -> None:
    """Warn (an error under --strict) for every generated page of docs_dir that is out of date."""
    for page in stale_pages(Path(config["docs_dir"])):
        log.warning("%s is out of date with the models: run %s", page, COMMAND)


def outside_links_as_text(markdown: str, page_dir: Path, docs_dir: Path) -> str:
    """markdown with each link to an existing file outside docs_dir replaced by the link's text."""
    docs_dir = docs_dir.resolve()

    def plain(m: re.Match) -> str:
        url = m.group(2)
        if re.match(r"[a-z][a-z0-9+.-]*:", url, flags=re.I) or url.startswith("/"):
            return m.group(0)
        target = (page_dir / url).resolve()
        if target.is_relative_to(docs_dir) or not target.exists():
            return m.group(0)
        return m.group(1)

    return _LINK.sub(plain, markdown)


def on_page_markdown(markdown: str, page, config, files) -> str:
    """The page's links to repository files outside docs/ become their text (see the module)."""
    docs_dir = Path(config["docs_dir"])
    return outside_links_as_text(markdown, (docs_dir / page.file.src_uri).parent, docs_dir)
