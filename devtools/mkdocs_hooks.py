"""MkDocs hook (mkdocs.yml `hooks:`): a stale generated page is a build warning.

So `mkdocs build --strict` fails when docs/preset-reference.md no longer matches the models, exactly
as tests/test_reference.py does.
"""

from __future__ import annotations

import logging
import sys
from pathlib import Path

_ROOT = Path(__file__).resolve().parent.parent
if str(_ROOT) not in sys.path:  # the mkdocs script's sys.path does not hold the checkout
    sys.path.insert(0, str(_ROOT))

from devtools.docs_sections import COMMAND, stale_pages  # noqa: E402

log = logging.getLogger("mkdocs.hooks.generated_pages")


def on_pre_build(config) -> None:
    """Warn (an error under --strict) for every generated page of docs_dir that is out of date."""
    for page in stale_pages(Path(config["docs_dir"])):
        log.warning("%s is out of date with the models: run %s", page, COMMAND)
