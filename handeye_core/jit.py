"""numba, set up once for handeye_core: where compiled code is cached, and the compile notice.

Every compiled function of the core (kernel.py, the laws/ compiled by controllers/) is
``@njit(cache=True)``: the first use compiles it and writes the machine code to a cache, later
processes load it. The cache lives beside the package (``handeye_core/__pycache__/numba``) when
that folder is writable, else in the user's cache folder (``$XDG_CACHE_HOME/handeye/numba``), in
a subfolder named by a digest of every compiled source file. numba checks only the timestamp of a
function's own file, so a kernel cached before a law it inlines was edited (a ``git pull`` that
touches only laws/ibvs.py) would otherwise keep running the old law. The folder is chosen here
before numba is imported (numba reads NUMBA_CACHE_DIR once); an explicit NUMBA_CACHE_DIR is left
alone. The first compilation in a process prints one line on stderr."""

from __future__ import annotations

import hashlib
import os
import sys
from pathlib import Path


def source_digest(package: Path) -> str:
    """A short digest of the core's compiled sources (kernel.py, jit.py, the laws' table and
    modules laws/*.py and lawkit.py, command.py, frame.py, events.py, raster.py,
    controllers/*.py)."""
    h = hashlib.sha256()
    files = [package / "kernel.py", package / "jit.py", package / "lawkit.py",
             *sorted((package / "laws").glob("*.py")),
             package / "command.py", package / "frame.py",
             package / "events.py", package / "raster.py",
             *sorted((package / "controllers").glob("*.py"))]
    for f in files:
        if f.is_file():
            h.update(f.name.encode())
            h.update(f.read_bytes())
    return h.hexdigest()[:16]


def cache_dir(package: Path, env: dict, writable=os.access) -> str | None:
    """Where the compiled kernel is cached: None when NUMBA_CACHE_DIR is set (the user's choice),
    else ``package/__pycache__/numba/DIGEST`` when the package folder is writable, else
    ``$XDG_CACHE_HOME/handeye/numba/DIGEST`` (~/.cache/handeye/numba/DIGEST)."""
    if env.get("NUMBA_CACHE_DIR"):
        return None
    cache = package / "__pycache__"
    if writable(package, os.W_OK) and (not cache.exists() or writable(cache, os.W_OK)):
        base = str(cache / "numba")
    else:
        xdg = env.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
        base = os.path.join(xdg, "handeye", "numba")
    return os.path.join(base, source_digest(package))


def _set_cache_dir() -> None:
    where = cache_dir(Path(__file__).resolve().parent, dict(os.environ))
    if where is not None:
        os.environ["NUMBA_CACHE_DIR"] = where


_set_cache_dir()  # before numba is imported: numba reads NUMBA_CACHE_DIR once, at import

import numba  # noqa: E402
from numba import prange, typeof, types  # noqa: E402
from numba.extending import overload  # noqa: E402
from numba.core.dispatcher import Dispatcher  # noqa: E402
from numba.core import event as _numba_event  # noqa: E402
from numba.core.cpu import CPUTargetOptions as _CPUTargetOptions  # noqa: E402

_HAS_NRT_OPTION = hasattr(_CPUTargetOptions, "_nrt")  # numba's private switch (0.68 has it)


def njit(*args, **kwargs):
    """numba.njit for the core, with two defaults that matter for speed (not for results):

    - error_model="numpy": a division by zero gives inf or nan (caught by the kernel's divergence
      rule) instead of raising, so the compiled code carries no zero check per division;
    - no reference counting of arrays (numba's private ``_nrt`` option off): numba otherwise
      counts every array argument and every array variable of an inlined function with atomic
      increments, which cost about as much as the whole closed-loop step (measured with perf)
      and, in a batch, contend between threads on the shared meminfo of the member arrays. A
      function compiled so must not create arrays; the few that do (the kernel's entry points,
      which allocate scratch) ask for ``_nrt=True``. The option being private, a numba that no
      longer has it gets plain njit (slower, same results) instead of an error.
    """
    kwargs.setdefault("error_model", "numpy")
    if _HAS_NRT_OPTION:
        kwargs.setdefault("_nrt", False)
    else:
        kwargs.pop("_nrt", None)
    return numba.njit(*args, **kwargs)


class _CompileNotice(_numba_event.Listener):
    """Says once, on the terminal, that the kernel is being compiled (a cache miss)."""

    said = False

    def on_start(self, event) -> None:
        if not _CompileNotice.said:
            _CompileNotice.said = True
            # On its own line: a progress bar (sweep, tune, study) may be mid-line ("\r...").
            clear = "\r\033[K" if sys.stderr.isatty() else "\n"
            print(f"{clear}compiling the simulation kernel (first run only)", file=sys.stderr,
                  flush=True)

    def on_end(self, event) -> None:
        pass


_numba_event.register("numba:compile", _CompileNotice())


def mute_compile_notice() -> None:
    """No "compiling" notice from this process: a dashboard's background child (a live view, a
    job's worker), whose terminal has said "ready" already, where the notice would only confuse."""
    _CompileNotice.said = True


__all__ = ["Dispatcher", "cache_dir", "mute_compile_notice", "njit", "overload", "prange",
           "typeof", "types"]
