"""Files on disk: the one atomic writer and the one bounded reader of regular files.

Every file handeye_core writes goes through :func:`atomic_writer` (a reader sees the old file or
the whole new one, never half); every file it reads from a user path goes through
:func:`read_regular_bytes` (a regular file only, at most a size limit, never blocking on a FIFO).
Errors name the user's path, never a temporary file.

Outputs the user names (``--out``, ``--report``, ``--viser``, study and report folders) are
checked before any work by :func:`check_output` / :func:`check_output_folder`, and written inside
:func:`writing`, which turns every OSError (a full disk included) into one :class:`OutputError`
line naming the path and the reason.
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

from .errors import OutputError, PresetError, clip

#: The longest name of one path component, and of a whole path, in bytes (Linux's NAME_MAX and
#: PATH_MAX less its NUL); longer ones fail every system call with ENAMETOOLONG.
NAME_MAX = 255
PATH_MAX = 4095


def path_problem(path: str | Path) -> str | None:
    """Why no system call can take ``path`` (a name too long, a path too long, a NUL), counted
    from the text alone, before anything is opened; None when it may."""
    raw = os.fsencode(path)
    if not raw:  # Path("") is ".": an empty --out would write into the current folder
        return "the path is empty; give a file or folder name (. for the current folder)"
    if b"\0" in raw:
        return "the path contains a NUL character"
    if len(raw) > PATH_MAX:
        return f"the path is {len(raw):,} bytes long; the limit is {PATH_MAX:,}"
    longest = max(len(part) for part in raw.split(b"/"))
    if longest > NAME_MAX:
        return f"a name in the path is {longest:,} bytes long; the limit is {NAME_MAX}"
    return None


def path_refusal(label: str, path: str | Path) -> str | None:
    """The one refusal line for a ``path`` that ``path_problem`` refuses (``label``, then the path
    cut to 80 characters, then why); None when it may be used."""
    problem = path_problem(path)
    if problem is None:
        return None
    shown = clip(str(path)) if str(path) else "''"
    return f"{label}{' ' if label else ''}{shown}: {problem}"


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


def _why(exc: OSError) -> str:
    return exc.strerror or str(exc) or type(exc).__name__


def _probe_folder(flag: str, path: Path, folder: Path, prefix: str) -> None:
    """Create and remove a temporary file in ``folder`` (the writers put theirs there)."""
    probe = folder / f".{prefix}.{secrets.token_hex(4)}.tmp"
    try:
        os.close(os.open(probe, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600))
    except OSError as exc:
        raise OutputError(f"{flag} {path}: cannot write into {folder}: {_why(exc)}") from None
    with contextlib.suppress(OSError):
        os.unlink(probe)


def check_output(flag: str, path: str | Path, suffixes: tuple[str, ...] | list[str] | None = None,
                 what: str = "") -> Path:
    """Refuse an output file that cannot be written, before any work is done (OutputError).

    ``suffixes`` are the endings allowed (None: any); ``what`` says what the file is ("trace
    files end in .csv or .npz"). The folder must exist and take a temporary file.
    """
    refused = path_refusal(flag, path)
    if refused:
        raise OutputError(refused)
    path = Path(path)
    if suffixes is not None and path.suffix not in suffixes:
        raise OutputError(f"{flag} {path}: {what}")
    parent = path.parent if str(path.parent) else Path(".")
    if path.is_dir():
        raise OutputError(f"{flag} {path}: is a directory; give a file name")
    if not parent.exists():
        raise OutputError(f"{flag} {path}: the folder {parent} does not exist")
    if not parent.is_dir():
        raise OutputError(f"{flag} {path}: {parent} is not a folder")
    if path.exists() and not path.is_file():
        raise OutputError(f"{flag} {path}: exists and is not a regular file")
    _probe_folder(flag, path, parent, path.name)
    return path


def check_output_folder(flag: str, path: str | Path) -> Path:
    """An output folder made ready before any work is done: created if missing, and refused
    (OutputError) when it is a file, cannot be created or cannot be written into."""
    refused = path_refusal(flag, path)
    if refused:
        raise OutputError(refused)
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise OutputError(f"{flag} {path}: exists and is not a folder")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{flag} {path}: cannot create the folder: {_why(exc)}") from None
    _probe_folder(flag, path, path, "probe")
    return path


@contextlib.contextmanager
def writing(flag: str, path: str | Path) -> Iterator[None]:
    """Turn an OSError raised inside (a full disk, a folder gone read-only) into one OutputError
    line naming the user's ``path`` (the writers' temporary files are never named)."""
    try:
        yield
    except OutputError:
        raise
    except OSError as exc:
        raise OutputError(f"{flag} {path}: cannot write: {_why(exc)}") from None
