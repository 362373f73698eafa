"""numba, set up once for handeye_core: where compiled code is cached, and the compile notice.

Every compiled function of the core (kernel.py, controllers/) is ``@njit(cache=True)``: the first
use compiles it and writes the machine code to a cache, later processes load it. The cache is
numba's default, beside the package, when that folder is writable, else the user's cache folder
(``$XDG_CACHE_HOME/handeye/numba``), chosen here before numba is imported (numba reads
NUMBA_CACHE_DIR once). The first compilation in a process prints one line on stderr.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path


def cache_dir(package: Path, env: dict, writable=os.access) -> str | None:
    """Where the compiled kernel is cached: None (numba's default, beside the package) when the
    package folder is writable or NUMBA_CACHE_DIR is set, else the user's cache folder,
    $XDG_CACHE_HOME/handeye/numba (~/.cache/handeye/numba)."""
    if env.get("NUMBA_CACHE_DIR"):
        return None
    cache = package / "__pycache__"
    if writable(package, os.W_OK) and (not cache.exists() or writable(cache, os.W_OK)):
        return None
    base = env.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "handeye", "numba")


def _set_cache_dir() -> None:
    where = cache_dir(Path(__file__).resolve().parent, dict(os.environ))
    if where is not None:
        os.environ["NUMBA_CACHE_DIR"] = where


_set_cache_dir()  # before numba is imported: numba reads NUMBA_CACHE_DIR once, at import

from numba import njit, prange  # noqa: E402
from numba.core import event as _numba_event  # noqa: E402


class _CompileNotice(_numba_event.Listener):
    """Says once, on the terminal, that the kernel is being compiled (a cache miss)."""

    said = False

    def on_start(self, event) -> None:
        if not _CompileNotice.said:
            _CompileNotice.said = True
            print("compiling the simulation kernel (first run only)", file=sys.stderr, flush=True)

    def on_end(self, event) -> None:
        pass


_numba_event.register("numba:compile", _CompileNotice())

__all__ = ["cache_dir", "njit", "prange"]
