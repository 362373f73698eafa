"""Files on disk: the one atomic writer and the one bounded reader of regular files.

Every file handeye_core writes goes through :func:`atomic_writer` (a reader sees the old file or
the whole new one, never half); every file it reads from a user path goes through
:func:`read_regular_bytes` (a regular file only, at most a size limit, never blocking on a FIFO).
Errors name the user's path, never a temporary file.
"""

from __future__ import annotations

import contextlib
import os
import re
import secrets
import stat
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO, Any

from .errors import PresetError


def _temporary_name(path: Path) -> Path:
    """``.NAME.XXXXXXXX.tmp`` beside ``path``: hidden, and matched by _STALE for clean-up."""
    return path.with_name(f".{path.name}.{secrets.token_hex(4)}.tmp")


_STALE = re.compile(r"^\..+\.[A-Za-z0-9_]{8}\.tmp$")


@contextlib.contextmanager
def atomic_writer(path: str | Path, binary: bool = False) -> Iterator[IO[Any]]:
    """Open a temporary file beside ``path`` for writing; on success it replaces ``path``.

    The one atomic-write helper (presets, schema, sweep CSVs; streamed writers too): ``path`` is
    either the old file or the whole new one, never half. An existing file keeps its mode; a new one
    gets 0666 less the umask (0644 under the usual umask 022), like any file a program creates. An
    OSError names ``path``, never the temporary file; on any error the temporary is removed.
    """
    path = Path(path)
    try:
        mode = stat.S_IMODE(os.stat(path).st_mode)
    except FileNotFoundError:
        mode = None
    except OSError as exc:
        raise OSError(exc.errno, exc.strerror, str(path)) from None
    tmp = _temporary_name(path)
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)  # the kernel applies umask
    except OSError as exc:
        raise OSError(exc.errno, exc.strerror, str(path)) from None
    try:
        with os.fdopen(fd, "wb" if binary else "w", **({} if binary else {"encoding": "utf-8"})) \
                as handle:
            if mode is not None:
                os.fchmod(handle.fileno(), mode)
            yield handle
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException as exc:
        tmp.unlink(missing_ok=True)
        if isinstance(exc, OSError):
            raise OSError(exc.errno, exc.strerror, str(path)) from None
        raise
    try:  # make the rename itself durable
        dir_fd = os.open(path.parent, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(dir_fd)
    except OSError:
        pass
    finally:
        os.close(dir_fd)


def atomic_write_text(path: str | Path, text: str) -> None:
    """Write text atomically (see atomic_writer for the file's mode and the errors)."""
    with atomic_writer(path) as handle:
        handle.write(text)


def remove_stale_temporaries(folder: str | Path, min_age_s: float = 60.0) -> list[Path]:
    """Delete temporaries of atomic_write_text that a killed process left in ``folder``.

    Only regular files of our naming (``.NAME.XXXXXXXX.tmp``) older than ``min_age_s`` go, so a
    save in progress elsewhere is never disturbed. Returns what was removed.
    """
    removed = []
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return removed
    now = time.time()
    for entry in entries:
        try:
            if (_STALE.match(entry.name) and entry.is_file(follow_symlinks=False)
                    and now - entry.stat(follow_symlinks=False).st_mtime >= min_age_s):
                os.unlink(entry.path)
                removed.append(Path(entry.path))
        except OSError:
            continue
    return removed


_KINDS = ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO"), (stat.S_ISCHR, "a device"),
          (stat.S_ISBLK, "a device"), (stat.S_ISSOCK, "a socket"))


def _not_regular(path: Path, mode: int, noun: str, error: Callable[[list[str]], Exception]) \
        -> Exception:
    what = next((name for test, name in _KINDS if test(mode)), "not a regular file")
    return error([f"{path}: cannot read: {what}, not a {noun} file"])


def read_regular_bytes(path: str | Path, check_size: Callable[[int, str], None],
                       noun: str = "preset",
                       error: Callable[[list[str]], Exception] = PresetError) -> bytes:
    """The bytes of a regular file whose size ``check_size(size, source)`` accepts; never blocks.

    A FIFO, device or directory is refused from its stat, before it is opened; the file is then
    opened non-blocking and checked again, so a FIFO swapped in between cannot hang the reader,
    and its size is checked again as it is read (it may grow). ``check_size`` raises to refuse;
    every other problem is raised as ``error([one line])`` naming ``path`` and the ``noun``.
    """
    path = Path(path)
    try:
        if not stat.S_ISREG((st := os.stat(path)).st_mode):
            raise _not_regular(path, st.st_mode, noun, error)
        check_size(st.st_size, str(path))
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_NOCTTY", 0))
        try:
            if not stat.S_ISREG((st := os.fstat(fd)).st_mode):
                raise _not_regular(path, st.st_mode, noun, error)
            chunks, size = [], 0
            while chunk := os.read(fd, 1 << 16):
                chunks.append(chunk)
                size += len(chunk)
                check_size(size, str(path))  # it grew since the stat
        finally:
            os.close(fd)
    except OSError as exc:
        raise error([f"{path}: cannot read: {exc.strerror or exc}"]) from None
    return b"".join(chunks)
