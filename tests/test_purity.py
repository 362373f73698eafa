"""handeye_core is a pure library: no GUI, no threads, nothing of app."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

CORE = Path(__file__).resolve().parent.parent / "handeye_core"
FORBIDDEN = {"viser", "app", "threading", "asyncio", "multiprocessing", "concurrent"}


@pytest.mark.parametrize("path", sorted(CORE.rglob("*.py")), ids=lambda p: str(p.relative_to(CORE)))
def test_core_module_imports_nothing_of_the_gui_or_threads(path):
    tree = ast.parse(path.read_text(encoding="utf-8"))
    imported = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            imported |= {alias.name.split(".")[0] for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            imported.add(node.module.split(".")[0])
    assert not imported & FORBIDDEN, f"{path.relative_to(CORE)} imports {sorted(imported & FORBIDDEN)}"


def test_core_imports_and_runs_without_dask_or_matplotlib():
    """The optional extras stay optional: with dask, distributed and matplotlib made unimportable,
    every core module imports and a chunked study runs in-process."""
    import subprocess
    import sys

    code = """
import sys
class Block:
    def find_spec(self, name, path=None, target=None):
        if name.split('.')[0] in ('dask', 'distributed', 'matplotlib'):
            raise ImportError('blocked: ' + name)
sys.meta_path.insert(0, Block())
import importlib, pathlib
for p in sorted(pathlib.Path('handeye_core').rglob('*.py')):
    parts = p.with_suffix('').parts
    importlib.import_module('.'.join(parts[:-1] if parts[-1] == '__init__' else parts))
from handeye_core.presets import load_builtin
from handeye_core.study import StudyPreset, StudySpec, run_study
p = load_builtin('paper-simulation', overrides={'scenario.duration_s': 0.5})
result, _ = run_study(StudySpec([StudyPreset('a', p)], (0.0, 10.0), (0.0,), None, 1, None))
assert len(result.rows) == 2
print('ok')
"""
    out = subprocess.run([sys.executable, "-c", code], cwd=CORE.parent, capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr
