# The docs site: `pip install -e ".[docs]"`, then `mkdocs serve` (or `mkdocs build --strict`, which
# tests/test_docs.py runs: a broken link or anchor, or a stale generated page, fails the suite).
site_name: handeye
site_description: Tune the ADRC of calibration-free robotic hand-eye coordination live in a browser
docs_dir: docs
site_dir: site

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy

# A new page is one line in this nav (its title is the page's first heading). A page not (yet) in
# it is still built and linkable: mkdocs reports it only at INFO level, so it never fails --strict.
# An entry naming a missing page does fail, so pages announced by other branches wait, commented
# out, where they belong: uncomment the line when the page lands.
nav:
  - Home: index.md
  - Using handeye:
      - dashboard-first-run.md
      - dashboard.md
      - command-line.md
      - presets.md
      - reports-and-sessions.md
      - images-and-rig.md
      - export.md
  - Compare and tune:
      - baselines.md
      - sweeps.md
      - tuning.md
      - robust-tuning.md
      - studies.md
      - dask.md
  - The model:
      - model.md
      - limits.md
      - disturbances.md
      - mujoco.md
      - analysis.md
  - Speed: speed.md
  - Inside:
      - layout.md
      - architecture.md
      - architecture-threads.md
      - input-safety.md
  - Reference:
      - preset-reference.md
      - api.md

validation:
  nav:
    omitted_files: info
    not_found: warn
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn

markdown_extensions:
  - toc:
      permalink: true
  - admonition
  - attr_list
  - tables
  - pymdownx.superfences

hooks:
  - devtools/mkdocs_hooks.py   # a stale generated page (preset reference) is a warning

plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: null    # the docstrings are plain prose with ``code``
            extensions:
              - devtools/griffe_roles.py:SphinxRoles   # :func:`x` is shown as `x`
            show_submodules: true
            show_source: false
            show_root_heading: true
            heading_level: 2
            members_order: source
