"""TOML presets: load with clear errors, dotted-key overrides, atomic save, built-in lookup.

A preset file is the TOML form of :class:`handeye_core.params.Preset`. Every problem is reported as
one line ``<source>: <dotted.key>: <rule> (got <value>)`` through :class:`PresetError`; an unknown
key is named with the closest known name (``controller.x.kO: unknown key (did you mean k0?)``).

Bounded by default: a preset file or upload larger than :data:`MAX_BYTES` or nested deeper than
:data:`MAX_NESTING` is refused with one line before it is parsed; only regular files are read
(a FIFO, a device or a directory is refused without blocking); an error shows at most
:data:`MAX_PROBLEMS` lines and cuts every echoed value to :data:`MAX_VALUE_CHARS` characters.
"""

from __future__ import annotations

import contextlib
import copy
import difflib
import functools
import json
import os
import re
import secrets
import stat
import time
import tomllib
import typing
from collections.abc import Iterable, Iterator, Mapping
from importlib import resources
from pathlib import Path
from typing import IO, Any

import tomli_w
from pydantic import BaseModel, ValidationError

from .controllers import CONTROLLERS
from .params import GAIN_NAMES, ControllerParams, Preset

BUILTIN_PACKAGE = "handeye_presets"
DEFAULT_PRESET = "paper-simulation"
_NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")


#: Largest preset file or upload, bytes (the shipped presets are about 2 kB).
MAX_BYTES = 1_000_000
#: Deepest nesting of tables, dotted keys, arrays and inline tables (a preset needs 5).
MAX_NESTING = 16
#: Problem lines shown at most; the rest are counted in one "... and N more" line.
MAX_PROBLEMS = 20
#: Longest echoed value (and key part) in a problem line, characters.
MAX_VALUE_CHARS = 80
_MAX_LINE_CHARS = 4 * MAX_VALUE_CHARS


def clip(text: str, limit: int = MAX_VALUE_CHARS) -> str:
    """``text`` cut to ``limit`` characters, the cut marked with an ellipsis."""
    return text if len(text) <= limit else text[: limit - 1] + "…"


class PresetError(ValueError):
    """A preset that cannot be used; ``problems`` holds one readable line per problem.

    At most :data:`MAX_PROBLEMS` lines are kept, then one line "… and N more" (``more`` counts
    problems the caller did not even format); no line is longer than a few hundred characters.
    """

    def __init__(self, problems: list[str], more: int = 0):
        lines = [clip(str(line), _MAX_LINE_CHARS) for line in problems[:MAX_PROBLEMS]]
        hidden = len(problems) - len(lines) + more
        if hidden > 0:
            lines.append(f"… and {hidden} more")
        super().__init__("\n".join(lines))
        self.problems = lines


def _number(x: Any) -> str:
    return f"{x:g}" if isinstance(x, float) else str(x)


def _rule(error: Mapping[str, Any]) -> str:
    """Turn one pydantic error into the rule it broke, in plain words."""
    kind, ctx = error["type"], error.get("ctx") or {}
    rules = {
        "greater_than": lambda: f"must be > {_number(ctx.get('gt'))}",
        "greater_than_equal": lambda: f"must be >= {_number(ctx.get('ge'))}",
        "less_than": lambda: f"must be < {_number(ctx.get('lt'))}",
        "less_than_equal": lambda: f"must be <= {_number(ctx.get('le'))}",
        "finite_number": lambda: "must be a finite number",
        "extra_forbidden": lambda: "unknown key",
        "missing": lambda: "missing",
        "float_type": lambda: "must be a number",
        "float_parsing": lambda: "must be a number",
        "int_type": lambda: "must be a whole number",
        "int_parsing": lambda: "must be a whole number",
        "int_from_float": lambda: "must be a whole number",
        "bool_type": lambda: "must be true or false",
        "bool_parsing": lambda: "must be true or false",
        "string_type": lambda: "must be a string",
        "literal_error": lambda: f"must be one of {ctx.get('expected')}",
        "tuple_type": lambda: "must be a list",
        "too_short": lambda: f"must have at least {ctx.get('min_length')} entries",
        "too_long": lambda: f"must have at most {ctx.get('max_length')} entries",
        "model_type": lambda: "must be a table",
        "model_attributes_type": lambda: "must be a table",
        "dict_type": lambda: "must be a table",
    }
    if kind in rules:
        return rules[kind]()
    if kind == "value_error":
        return str(ctx.get("error", error["msg"]))
    return error["msg"]


def _format_value(value: Any) -> str:
    """A value as the user wrote it (TOML spelling of booleans), cut to MAX_VALUE_CHARS."""
    if isinstance(value, dict):
        return "a table"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        shown = []
        for item in value:  # stop early: a 30 000-entry list is never rendered whole
            shown.append(_format_value(item))
            if sum(len(t) + 2 for t in shown) > MAX_VALUE_CHARS:
                break
        return clip("[" + ", ".join(shown) + ("" if len(shown) == len(value) else ", ...") + "]")
    return clip(repr(value) if isinstance(value, str) else str(value))


_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


def _dotted(loc: Iterable[Any]) -> str:
    """A location as a TOML dotted key: bare parts as they are, any other part quoted."""
    return ".".join(clip(str(part) if _BARE_KEY.match(str(part)) else json.dumps(str(part)))
                    for part in loc)


def format_validation_error(exc: ValidationError, source: str) -> list[str]:
    """One line per problem: ``source: dotted.key: rule (got value)``."""
    lines = []
    for error in exc.errors():
        loc = _dotted(error["loc"])
        rule = _rule(error)
        # A rule that spans keys names its key in its message ("camera.frame_period_s: ...").
        if ": " in rule and rule.split(": ", 1)[0].replace(".", "").replace("_", "").isalnum():
            key, rule = rule.split(": ", 1)
            loc = f"{loc}.{key}" if loc and not key.startswith(loc) and "." not in key else key
        text = f"{source}: {loc or '(preset)'}: {rule}"
        shown = "(got" in rule or error["type"] in ("missing", "extra_forbidden") \
            or isinstance(error.get("input"), dict) or "input" not in error
        if not shown:
            text += f" (got {_format_value(error['input'])})"
        lines.append(text)
    return lines


#: Tables a preset file must have (the rest default to the paper's section 4.1).
REQUIRED_TABLES = ("controller", "scenario", "noise", "sim")


def _missing(data: Mapping[str, Any], source: str) -> list[str]:
    """Required tables and, for a law that requires them (ADRC), all 13 gains of both axes."""
    problems = [f"{source}: {name}: missing section" for name in REQUIRED_TABLES
                if not isinstance(data.get(name), dict)]
    controller = data.get("controller")
    default_kind = ControllerParams.model_fields["kind"].default
    law = CONTROLLERS.get(controller.get("kind", default_kind)) if isinstance(controller, dict) \
        else None
    if law is not None and law.requires_gains:
        for axis in ("x", "y"):
            gains = controller.get(axis)
            if not isinstance(gains, dict):
                problems.append(f"{source}: controller.{axis}: missing section")
                continue
            problems += [f"{source}: controller.{axis}.{name}: missing"
                         for name in GAIN_NAMES if name not in gains]
    return problems


# -- unknown keys ---------------------------------------------------------------------------------
@functools.cache
def _children(model: type[BaseModel]) -> dict[str, tuple[str, type[BaseModel]] | None]:
    """Per field of ``model``: ("table", M) or ("list", M) when it holds sub-models, else None.

    Derived from the pydantic annotations (``AxisGains``, ``tuple[Waypoint, ...]``,
    ``TuneProvenance | None``), so the known names are never typed twice.
    """
    out: dict[str, tuple[str, type[BaseModel]] | None] = {}
    for name, info in model.model_fields.items():
        out[name] = None
        ann = info.annotation
        if isinstance(ann, type) and issubclass(ann, BaseModel):
            out[name] = ("table", ann)
            continue
        args = [a for a in typing.get_args(ann) if a is not type(None) and a is not Ellipsis]
        if len(args) == 1 and isinstance(args[0], type) and issubclass(args[0], BaseModel):
            out[name] = ("list" if typing.get_origin(ann) is tuple else "table", args[0])
    return out


def suggest(name: str, known: Iterable[str]) -> str | None:
    """The known name closest to a mistyped ``name`` (difflib), or None when none is close."""
    lowered = {k.lower(): k for k in known}
    match = difflib.get_close_matches(name.lower(), list(lowered), n=1, cutoff=0.5)
    return lowered[match[0]] if match else None


def _unknown_keys(data: Mapping[str, Any]) -> Iterator[tuple[tuple[Any, ...], bool]]:
    """(location, is a table) of every key the models do not know, in document order."""
    stack: list[Iterator[tuple[tuple[Any, ...], Any, type[BaseModel]]]] = [
        iter([((), data, Preset)])]
    while stack:  # no recursion: the depth of data is bounded, but explicit is cheaper
        item = next(stack[-1], None)
        if item is None:
            stack.pop()
            continue
        loc, node, model = item
        children = _children(model)
        subs = []
        for key, value in node.items():
            if key not in children:
                yield (*loc, key), isinstance(value, dict)
                continue
            child = children[key]
            if child is None:
                continue
            kind, sub = child
            if kind == "table" and isinstance(value, dict):
                subs.append(((*loc, key), value, sub))
            elif kind == "list" and isinstance(value, list):
                subs += [((*loc, key, i), v, sub) for i, v in enumerate(value) if isinstance(v, dict)]
        stack.append(iter(subs))


def _model_at(loc: tuple[Any, ...]) -> type[BaseModel]:
    """The model of the table at a location that _unknown_keys walked through."""
    model: type[BaseModel] = Preset
    for part in loc:
        if not isinstance(part, int):
            model = _children(model)[part][1]  # type: ignore[index]
    return model


def _pop_unknown(raw: dict[str, Any], source: str) -> tuple[list[str], int]:
    """Remove the unknown keys from ``raw``; (the first ones' problem lines, how many more)."""
    found = list(_unknown_keys(raw))
    lines = []
    for loc, is_table in found[:MAX_PROBLEMS]:
        hint = suggest(str(loc[-1]), _children(_model_at(loc[:-1])))
        what = "unknown section" if is_table else "unknown key"
        lines.append(f"{source}: {_dotted(loc)}: {what}" + (f" (did you mean {hint}?)" if hint else ""))
    for loc, _ in found:
        node: Any = raw
        for part in loc[:-1]:
            node = node[part]
        node.pop(loc[-1], None)
    return lines, len(found) - len(lines)


# -- bounds -----------------------------------------------------------------------------------------
_TOKEN = re.compile(r"[#\"'\n=\[\]{},.]")
_STRINGS = {
    '"""': re.compile(r'"""(?:[^\\]|\\.)*?"""', re.DOTALL),
    "'''": re.compile(r"'''.*?'''", re.DOTALL),
    '"': re.compile(r'"(?:[^"\\\n]|\\.)*"'),
    "'": re.compile(r"'[^'\n]*'"),
}


def _skip_string(text: str, i: int) -> int:
    """The index after the TOML string starting at ``text[i]`` (the end of text if unterminated)."""
    quote = text[i] * 3 if text.startswith(text[i] * 3, i) else text[i]
    m = _STRINGS[quote].match(text, i)
    return m.end() if m else len(text)


def nesting_depth(text: str) -> int:
    """An upper bound of how deeply TOML ``text`` nests, found without parsing it.

    The sum of the dotted parts of the deepest [table] header, of the deepest key and of the
    deepest stack of open arrays and inline tables bounds the depth of the parsed document.
    Strings and comments are skipped. A linear scan: tomllib recurses on nested arrays and inline
    tables, so a deep document must be refused before it reaches tomllib.
    """
    header_max = key_max = bracket_max = 0
    stack: list[str] = []
    in_key, in_header, fresh, parts = True, False, True, 1
    pos, n = 0, len(text)
    while (m := _TOKEN.search(text, pos)) is not None:
        c, i = m.group(), m.start()
        if fresh and text[pos:i].strip():
            fresh = False
        pos = i + 1
        if c == "#":
            j = text.find("\n", pos)
            pos = n if j < 0 else j
        elif c in "\"'":
            pos, fresh = _skip_string(text, i), False
        elif c == "\n":
            if not stack and not in_header:
                in_key, fresh, parts = True, True, 1
        elif in_header:
            if c == ".":
                parts += 1
                header_max = max(header_max, parts)
            elif c == "]":
                in_header = False
        elif in_key:
            if c == "[" and fresh and not stack:
                in_header, parts, header_max = True, 1, max(header_max, 1)
            elif c == ".":
                parts += 1
            elif c == "=":
                in_key = False
            elif c == "}" and stack:
                stack.pop()
                in_key = False
            key_max = max(key_max, parts)
            fresh = False
        elif c in "[{":
            stack.append(c)
            bracket_max = max(bracket_max, len(stack))
            if c == "{":
                in_key, parts = True, 1
        elif c in "]}":
            if stack:
                stack.pop()
        elif c == "," and stack and stack[-1] == "{":
            in_key, parts = True, 1
    return header_max + key_max + bracket_max


def _data_depth(data: Any) -> int:
    """How deeply parsed data nests (tables and lists), without recursion; stops past the limit."""
    deepest, stack = 0, [(data, 0)]
    while stack:
        node, depth = stack.pop()
        values = list(node.values()) if isinstance(node, dict) else node
        deepest = max(deepest, depth + 1)
        if deepest > MAX_NESTING:
            break
        stack += [(v, depth + 1) for v in values if isinstance(v, (dict, list, tuple))]
    return deepest


def check_size(size: int, source: str) -> None:
    """Refuse a preset file or upload of ``size`` bytes above MAX_BYTES (one PresetError line)."""
    if size > MAX_BYTES:
        raise PresetError([f"{source}: too large for a preset ({size:,} bytes; the limit is "
                           f"{MAX_BYTES:,})"])


def _too_deep(source: str) -> PresetError:
    return PresetError([f"{source}: nested too deeply for a preset (more than {MAX_NESTING} "
                        "levels of tables, keys and arrays)"])


def parse_value(text: str) -> Any:
    """A ``--set`` value: a TOML value if it parses as one (1e-3, true, [1, 2]), else a string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def _default_at(path: list[str]) -> Any:
    node: Any = Preset().model_dump(mode="json")
    for part in path:
        node = node[int(part)] if isinstance(node, list) else node[part]
    return copy.deepcopy(node)


def get_key(preset: Preset, key: str) -> Any:
    """The value at a dotted key (``controller.x.k0``, ``camera.euler_deg.0``) of a preset."""
    node: Any = preset
    for part in key.split("."):
        node = node[int(part)] if part.isdigit() else getattr(node, part)
    return node


def apply_overrides(data: dict[str, Any], overrides: Mapping[str, Any], source: str) -> dict[str, Any]:
    """A copy of the raw preset ``data`` with dotted keys set (``camera.euler_deg.0`` indexes a list)."""
    data = copy.deepcopy(data)
    for key, value in overrides.items():
        parts = key.split(".")
        if not all(parts):
            raise PresetError([f"{source}: {clip(key)}: not a dotted key"])
        node: Any = data
        for depth, part in enumerate(parts[:-1]):
            nxt = parts[depth + 1]
            if isinstance(node, list):
                if not part.isdigit() or int(part) >= len(node):
                    raise PresetError([f"{source}: {clip(key)}: index out of range "
                                       f"(list of {len(node)})"])
                node = node[int(part)]
                continue
            if not isinstance(node, dict):
                raise PresetError([f"{source}: {clip(key)}: {clip('.'.join(parts[:depth]))} "
                                   "is not a table"])
            if part not in node:
                try:
                    node[part] = _default_at(parts[: depth + 1]) if nxt.isdigit() else {}
                except (KeyError, IndexError, ValueError, TypeError):
                    node[part] = {}  # an unknown name: reported with a suggestion on validation
            node = node[part]
        last = parts[-1]
        if isinstance(node, list):
            if not last.isdigit() or int(last) >= len(node):
                raise PresetError([f"{source}: {clip(key)}: index out of range (list of {len(node)})"])
            node[int(last)] = value
        elif isinstance(node, dict):
            node[last] = value
        else:
            raise PresetError([f"{source}: {clip(key)}: {clip('.'.join(parts[:-1]))} is not a table"])
    return data


def preset_from_dict(data: Mapping[str, Any], source: str = "<preset>",
                     overrides: Mapping[str, Any] | None = None) -> Preset:
    """Validate raw TOML data (plus overrides) into a Preset, or raise PresetError.

    A preset file must hold the tables of REQUIRED_TABLES and every ADRC gain of both axes, so a
    typo never silently falls back to a default; every unknown key is named with a suggestion.
    """
    if _data_depth(data) > MAX_NESTING:
        raise _too_deep(source)
    raw = apply_overrides(dict(data), overrides or {}, source)
    unknown, unnamed = _pop_unknown(raw, source)
    problems = unknown + _missing(raw, source)
    try:
        preset = Preset.model_validate(raw)
    except ValidationError as exc:
        problems += format_validation_error(exc, source)
    if problems or unnamed:
        raise PresetError(problems, more=unnamed)
    return preset


def loads(text: str, source: str = "<preset>", overrides: Mapping[str, Any] | None = None) -> Preset:
    """Parse and validate preset TOML text (size and nesting are checked first)."""
    check_size(len(text.encode("utf-8", "surrogatepass")), source)
    if nesting_depth(text) > MAX_NESTING:
        raise _too_deep(source)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise PresetError([f"{source}: invalid TOML: {clip(str(exc), 2 * MAX_VALUE_CHARS)}"]) from None
    except RecursionError:  # nesting_depth is an upper bound; this is a second line of defence
        raise _too_deep(source) from None
    return preset_from_dict(data, source, overrides)


def loads_bytes(content: bytes, source: str = "<preset>",
                overrides: Mapping[str, Any] | None = None) -> Preset:
    """Validate the bytes of an uploaded or read preset: size first, then UTF-8, then TOML."""
    check_size(len(content), source)
    try:
        text = content.decode("utf-8")
    except UnicodeDecodeError:
        raise PresetError([f"{source}: invalid TOML: not UTF-8 text"]) from None
    return loads(text, source, overrides)


_KINDS = ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO"), (stat.S_ISCHR, "a device"),
          (stat.S_ISBLK, "a device"), (stat.S_ISSOCK, "a socket"))


def _not_regular(path: Path, mode: int) -> PresetError:
    what = next((name for test, name in _KINDS if test(mode)), "not a regular file")
    return PresetError([f"{path}: cannot read: {what}, not a preset file"])


def read_preset_bytes(path: str | Path) -> bytes:
    """The bytes of a preset file: only a regular file of at most MAX_BYTES, never blocking.

    A FIFO, device or directory is refused from its stat, before it is opened; the file is then
    opened non-blocking and checked again, so a FIFO swapped in between cannot hang the reader.
    """
    path = Path(path)
    try:
        if not stat.S_ISREG((st := os.stat(path)).st_mode):
            raise _not_regular(path, st.st_mode)
        check_size(st.st_size, str(path))
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_NOCTTY", 0))
        try:
            if not stat.S_ISREG((st := os.fstat(fd)).st_mode):
                raise _not_regular(path, st.st_mode)
            chunks, size = [], 0
            while chunk := os.read(fd, 1 << 16):
                chunks.append(chunk)
                size += len(chunk)
                check_size(size, str(path))  # it grew since the stat
        finally:
            os.close(fd)
    except OSError as exc:
        raise PresetError([f"{path}: cannot read: {exc.strerror or exc}"]) from None
    return b"".join(chunks)


def load(path: str | Path, overrides: Mapping[str, Any] | None = None) -> Preset:
    """Read and validate a preset file (a regular file only; see read_preset_bytes)."""
    return loads_bytes(read_preset_bytes(path), str(path), overrides)


def to_dict(preset: Preset) -> dict[str, Any]:
    """The TOML-ready form of a preset (tuples as lists, unset optional keys left out)."""
    return preset.model_dump(mode="json", exclude_none=True)


HEADER = "# handeye preset. Reference: README.md; JSON Schema: `handeye-dashboard schema`.\n"


def dumps(preset: Preset, expect_comment: str = "") -> str:
    """The TOML text of a preset; loads(dumps(p)) == p.

    ``expect_comment`` (lines without the ``#``) is written just above the [expect] table, which
    comes last; tomli-w writes no comments, so the text is assembled here.
    """
    data = to_dict(preset)
    expect = data.pop("expect", None)
    text = HEADER + tomli_w.dumps(data)
    if expect is not None:
        note = "".join(f"# {line}".rstrip() + "\n" for line in expect_comment.splitlines())
        text += "\n" + note + tomli_w.dumps({"expect": expect})
    return text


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


def save(preset: Preset, path: str | Path, expect_comment: str = "") -> None:
    """Save a preset atomically (see atomic_write_text for the file's mode)."""
    atomic_write_text(path, dumps(preset, expect_comment))


def safe_preset_path(folder: str | Path, name: str) -> Path:
    """The file a preset called ``name`` is saved to inside ``folder``; refuses anything else.

    A name is a plain file name (letters, digits, ``_ . -``, at most 64, no leading dot),
    optionally ending in ``.toml``; it can never reach outside ``folder``.
    """
    stem = name.strip()
    if stem.endswith(".toml"):
        stem = stem[: -len(".toml")]
    if not _NAME_RE.match(stem) or ".." in stem:
        raise PresetError([f"preset name {name!r}: must be a plain file name of letters, digits, "
                           f"'_', '-' and '.' (at most 64, not starting with '.')"])
    folder = Path(folder).resolve()
    path = (folder / f"{stem}.toml").resolve()
    if path.parent != folder:
        raise PresetError([f"preset name {name!r}: must stay inside {folder}"])
    return path


def builtin_names() -> list[str]:
    """Names of the presets shipped with the package."""
    root = resources.files(BUILTIN_PACKAGE)
    return sorted(p.name[: -len(".toml")] for p in root.iterdir() if p.name.endswith(".toml"))


def builtin_text(name: str) -> str:
    """The TOML text of a built-in preset."""
    return resources.files(BUILTIN_PACKAGE).joinpath(f"{name}.toml").read_text(encoding="utf-8")


def load_builtin(name: str, overrides: Mapping[str, Any] | None = None) -> Preset:
    """Load a built-in preset by name."""
    if name not in builtin_names():
        raise PresetError([f"{name}: unknown preset (built-ins: {', '.join(builtin_names())})"])
    return loads(builtin_text(name), f"builtin:{name}", overrides)


def resolve(spec: str, presets_dir: str | Path | None = None,
            overrides: Mapping[str, Any] | None = None) -> tuple[str, Preset]:
    """Load a preset given as a path, a name in ``presets_dir``, or a built-in name.

    ``builtin:NAME`` (the label this returns for a built-in) always means the built-in.
    Returns (source label, preset).
    """
    if spec.startswith("builtin:"):
        return spec, load_builtin(spec.removeprefix("builtin:"), overrides)
    path = Path(spec)
    if path.suffix == ".toml" and path.exists() or os.sep in spec:
        return str(path), load(path, overrides)
    stem = spec[:-5] if spec.endswith(".toml") else spec
    if presets_dir is not None:
        candidate = Path(presets_dir) / f"{stem}.toml"
        if candidate.is_file():  # a directory or FIFO of that name is no preset: use the built-in
            return str(candidate), load(candidate, overrides)
    if stem in builtin_names():
        return f"builtin:{stem}", load_builtin(stem, overrides)
    if path.exists():
        return str(path), load(path, overrides)
    raise PresetError([f"{spec}: unknown preset: not a file, and not a built-in "
                       f"({', '.join(builtin_names())})"])


def list_folder(folder: str | Path) -> list[Path]:
    """The ``*.toml`` entries of a folder, sorted by name (not opened: a FIFO is listed, and
    refused when loaded)."""
    try:
        return sorted(Path(e.path) for e in os.scandir(folder)
                      if e.name.endswith(".toml") and not e.name.startswith("."))
    except OSError:
        return []


def parse_set_args(items: Iterable[str]) -> dict[str, Any]:
    """``["a.b=1", ...]`` from the command line into {"a.b": 1}; raises PresetError on a bad item."""
    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise PresetError([f"--set {clip(item)}: must be KEY=VALUE"])
        out[key.strip()] = parse_value(value.strip())
    return out
