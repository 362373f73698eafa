"""The kernel's set-up: where its compiled code is cached, and the one-line compile notice."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from handeye_core.jit import cache_dir


def test_cache_beside_a_writable_package(tmp_path):
    assert cache_dir(tmp_path, {}) is None


def test_cache_in_the_users_cache_folder_when_the_package_is_read_only(tmp_path):
    def read_only(path, mode):
        return False

    env = {"XDG_CACHE_HOME": str(tmp_path / "xdg")}
    assert cache_dir(tmp_path, env, read_only) == str(tmp_path / "xdg" / "handeye" / "numba")
    home = os.path.join(os.path.expanduser("~"), ".cache", "handeye", "numba")
    assert cache_dir(tmp_path, {}, read_only) == home


def test_an_explicit_numba_cache_dir_wins(tmp_path):
    assert cache_dir(tmp_path, {"NUMBA_CACHE_DIR": "/x"}, lambda p, m: False) is None


def test_first_run_says_it_compiles_in_one_line_and_a_cached_run_says_nothing(tmp_path):
    """A fresh cache compiles (one line on stderr); the next process loads it silently."""
    code = ("from handeye_core.controllers.ladrc import axis_update\n"
            "import numpy as np\n"
            "axis_update(np.zeros(4), 0, np.ones(4), 0, 1.0, 0.0, 1e-3, 1, 0.0)\n")
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)}
    root = Path(__file__).resolve().parents[1]
    runs = [subprocess.run([sys.executable, "-c", code], env=env,
                           cwd=root, capture_output=True, text=True, timeout=300)
            for _ in range(2)]
    assert all(r.returncode == 0 for r in runs), runs[0].stderr
    assert runs[0].stderr.strip().splitlines() == ["compiling the simulation kernel (first run only)"]
    assert runs[1].stderr.strip() == ""
