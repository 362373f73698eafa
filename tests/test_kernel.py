"""The kernel's set-up: where its compiled code is cached, and the one-line compile notice."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from handeye_core.jit import cache_dir


def _package(tmp_path: Path) -> Path:
    """A stand-in package folder holding copies of the core's compiled sources."""
    core = Path(__file__).resolve().parents[1] / "handeye_core"
    pkg = tmp_path / "pkg"
    for folder in ("controllers", "laws"):
        (pkg / folder).mkdir(parents=True)
        for f in (core / folder).glob("*.py"):
            (pkg / folder / f.name).write_bytes(f.read_bytes())
    for name in ("kernel.py", "jit.py", "lawkit.py"):
        (pkg / name).write_bytes((core / name).read_bytes())
    return pkg


def test_cache_beside_a_writable_package(tmp_path):
    pkg = _package(tmp_path)
    where = Path(cache_dir(pkg, {}))
    assert where.parent == pkg / "__pycache__" / "numba"


def test_cache_in_the_users_cache_folder_when_the_package_is_read_only(tmp_path):
    def read_only(path, mode):
        return False

    pkg = _package(tmp_path)
    env = {"XDG_CACHE_HOME": str(tmp_path / "xdg")}
    assert Path(cache_dir(pkg, env, read_only)).parent == tmp_path / "xdg" / "handeye" / "numba"
    home = Path(os.path.expanduser("~")) / ".cache" / "handeye" / "numba"
    assert Path(cache_dir(pkg, {}, read_only)).parent == home


def test_editing_a_law_moves_the_cache(tmp_path):
    """numba checks only a function's own file: the kernel inlines the laws, so a changed law
    must not load a kernel compiled with the old one. The cache folder follows the sources."""
    pkg = _package(tmp_path)
    before = cache_dir(pkg, {})
    law = pkg / "laws" / "ibvs.py"
    law.write_text(law.read_text() + "\n# edited\n")
    assert cache_dir(pkg, {}) != before
    assert cache_dir(pkg, {}) == cache_dir(pkg, {})  # and is stable otherwise


def test_an_explicit_numba_cache_dir_wins(tmp_path):
    assert cache_dir(tmp_path, {"NUMBA_CACHE_DIR": "/x"}, lambda p, m: False) is None


def test_first_run_says_it_compiles_in_one_line_and_a_cached_run_says_nothing(tmp_path):
    """A fresh cache compiles (one line on stderr); the next process loads it silently."""
    code = ("from handeye_core.controllers import law_module\n"
            "import numpy as np\n"
            "law_module('ladrc').axis_update(np.zeros(4), 0, np.ones(8), 0, 1.0, 0.0, 1e-3, 1, "
            "0.0, False)\n")
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)}
    root = Path(__file__).resolve().parents[1]
    runs = [subprocess.run([sys.executable, "-c", code], env=env,
                           cwd=root, capture_output=True, text=True, timeout=300)
            for _ in range(2)]
    assert all(r.returncode == 0 for r in runs), runs[0].stderr
    assert runs[0].stderr.strip().splitlines() == ["compiling the simulation kernel (first run only)"]
    assert runs[1].stderr.strip() == ""


def test_the_whole_kernel_with_its_registry_dispatch_loads_from_the_cache() -> None:
    """The law dispatch is built at import from the registry (closures, controllers/__init__.py);
    the kernel holding it must still be cached whole: once it is compiled (here, in this
    process), a new process runs every law and both kinematics without compiling anything."""
    from handeye_core.batch import run_batch
    from handeye_core.presets import load_builtin
    from handeye_core.sim import Simulation

    names = ("paper-simulation", "ibvs-circle", "broyden-circle", "ladrc-circle", "square-arm")
    code = ("from handeye_core.batch import run_batch\n"
            "from handeye_core.presets import load_builtin\n"
            "from handeye_core.sim import Simulation\n"
            f"ps = [load_builtin(n, overrides={{'scenario.duration_s': 0.2}}) for n in {names}]\n"
            "[Simulation(p).run() for p in ps]\n"
            "assert len(run_batch(ps * 2).metrics) == 10\n")
    presets = [load_builtin(n, overrides={"scenario.duration_s": 0.2}) for n in names]
    for p in presets:  # compile (or load) both entry points in this process
        Simulation(p).run()
    run_batch(presets * 2)
    root = Path(__file__).resolve().parents[1]
    run = subprocess.run([sys.executable, "-c", code], env=dict(os.environ), cwd=root,
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    assert run.stderr.strip() == ""
