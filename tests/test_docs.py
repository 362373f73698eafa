"""The docs site builds under `mkdocs build --strict` (no broken link or anchor, no stale generated
page), covers every page and every module of the library, and the README's links resolve."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from devtools.griffe_roles import plain_roles

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
README = ROOT / "README.md"
_LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)\)")


def _mkdocs(config: Path, site: Path) -> subprocess.CompletedProcess:
    """`mkdocs build --strict` of config into site, as CI would run it."""
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}
    return subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--config-file", str(config),
                           "--site-dir", str(site)], cwd=ROOT, env=env, capture_output=True, text=True,
                          timeout=600)


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    """The whole site, built once for this module."""
    out = tmp_path_factory.mktemp("site")
    done = _mkdocs(ROOT / "mkdocs.yml", out)
    assert done.returncode == 0, f"mkdocs build --strict failed:\n{done.stdout}\n{done.stderr}"
    return out


def _ids(html: str) -> set[str]:
    return set(re.findall(r'\bid="([^"]+)"', html))


def test_every_docs_page_is_built(site):
    for page in DOCS.rglob("*.md"):
        rel = page.relative_to(DOCS).with_suffix("")
        built = site / ("index.html" if rel.name == "index" else rel / "index.html")
        assert built.is_file(), f"docs/{page.relative_to(DOCS)} was not built"


def test_api_reference_documents_every_module_of_the_library(site):
    html = (site / "api" / "index.html").read_text(encoding="utf-8")
    ids = _ids(html)
    lib = ROOT / "handeye_core"
    modules = [".".join(p.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__")
               for p in lib.rglob("*.py") if not p.name.startswith("_") or p.name == "__init__.py"]
    missing = [m for m in modules if m not in ids]
    assert len(modules) > 20 and not missing, f"not in the API reference: {missing}"
    assert not re.search(r":(func|class|mod|meth|attr|data):`", html), "a Sphinx role shown as text"


def test_sphinx_roles_become_code_spans():
    assert plain_roles("see :func:`advance`, :class:`~handeye_core.arm.Arm` and ``x``") == \
        "see `advance`, `handeye_core.arm.Arm` and ``x``"


def _github_slug(heading: str) -> str:
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower())
    return text.replace(" ", "-")


def test_readme_links_point_at_files_and_headings_that_exist(site):
    text = README.read_text(encoding="utf-8")
    own = {_github_slug(h) for h in re.findall(r"^#{1,6} (.+)$", text, flags=re.M)}
    links = [t for t in _LINK.findall(text) if not re.match(r"[a-z]+:", t)]
    assert any(t.startswith("docs/") and t.endswith(".png") for t in links), "the screenshot"
    for target in links:
        path, _, anchor = target.partition("#")
        if not path:
            assert anchor in own, f"README: no heading for #{anchor}"
            continue
        assert (ROOT / path).exists(), f"README links to a missing {path}"
        if anchor:
            rel = Path(path).relative_to("docs").with_suffix("")
            html = (site / rel / "index.html").read_text(encoding="utf-8")
            assert anchor in _ids(html), f"README: {path} has no heading #{anchor}"


def _small_site(tmp_path: Path) -> Path:
    """A copy of docs/ and of mkdocs.yml (its nav, validation and hook; no API pages) to break,
    beside links to the rest of the repository (so ../tests/... is what it is in the checkout)."""
    docs = tmp_path / "docs"
    shutil.copytree(DOCS, docs)
    for entry in ROOT.iterdir():
        if entry.name not in ("docs", "site", "mkdocs.yml") and not entry.name.startswith("."):
            (tmp_path / entry.name).symlink_to(entry)
    config = yaml.safe_load((ROOT / "mkdocs.yml").read_text(encoding="utf-8"))
    config["docs_dir"] = str(docs)
    config["hooks"] = [str(ROOT / h) for h in config["hooks"]]
    config["plugins"] = ["search"]
    path = tmp_path / "mkdocs.yml"
    path.write_text(yaml.safe_dump(config), encoding="utf-8")
    return path


def test_a_stale_page_or_broken_link_fails_but_a_page_outside_the_nav_does_not(tmp_path):
    config = _small_site(tmp_path)
    docs = tmp_path / "docs"
    (docs / "new-topic.md").write_text("# A new topic\n\nSee [the model](model.md) and\n"
                                       "[`tests/test_docs.py`](../tests/test_docs.py).\n", encoding="utf-8")
    (docs / "broken.md").write_text("# Broken\n\nSee [gone](missing.md), [x](model.md#nowhere) and\n"
                                    "[`tests/nope.py`](../tests/nope.py).\n", encoding="utf-8")
    ref = docs / "preset-reference.md"
    ref.write_text(ref.read_text(encoding="utf-8").replace("| `controller.x.k0` |", "| `controller.x.kO` |"),
                   encoding="utf-8")
    done = _mkdocs(config, tmp_path / "site")
    assert done.returncode != 0
    warnings = [line for line in done.stderr.splitlines() if line.startswith("WARNING")]
    assert len(warnings) == 4, warnings
    assert "preset-reference.md is out of date with the models" in warnings[0]
    assert "missing.md" in done.stderr and "#nowhere" in done.stderr and "nope.py" in done.stderr
    # the page outside the nav is built and only mentioned at INFO level, so it never fails --strict
    assert "new-topic.md" in done.stderr and not any("new-topic" in w for w in warnings)
    html = (tmp_path / "site" / "new-topic" / "index.html").read_text(encoding="utf-8")
    assert "<code>tests/test_docs.py</code>" in html and "../tests/test_docs.py" not in html
