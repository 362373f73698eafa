"""TOML presets: load with clear errors, dotted-key overrides, atomic save, built-in lookup.

A preset file is the TOML form of :class:`handeye_core.params.Preset`. Every problem is reported as
one line ``<source>: <dotted.key>: <rule> (got <value>)`` through :class:`PresetError`.
"""

from __future__ import annotations

import copy
import os
import re
import tempfile
import tomllib
from collections.abc import Iterable, Mapping
from importlib import resources
from pathlib import Path
from typing import Any

import tomli_w
from pydantic import ValidationError

from .controllers import CONTROLLERS
from .params import GAIN_NAMES, Preset

BUILTIN_PACKAGE = "handeye_presets"
DEFAULT_PRESET = "paper-simulation"
_NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")


class PresetError(ValueError):
    """A preset that cannot be used; ``problems`` holds one readable line per problem."""

    def __init__(self, problems: list[str]):
        super().__init__("\n".join(problems))
        self.problems = problems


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
    if isinstance(value, dict):
        return "a table"
    return repr(value) if isinstance(value, str) else str(value)


def format_validation_error(exc: ValidationError, source: str) -> list[str]:
    """One line per problem: ``source: dotted.key: rule (got value)``."""
    lines = []
    for error in exc.errors():
        loc = ".".join(str(part) for part in error["loc"])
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
    law = CONTROLLERS.get(controller.get("kind", "adrc")) if isinstance(controller, dict) else None
    if law is not None and law.requires_gains:
        for axis in ("x", "y"):
            gains = controller.get(axis)
            if not isinstance(gains, dict):
                problems.append(f"{source}: controller.{axis}: missing section")
                continue
            problems += [f"{source}: controller.{axis}.{name}: missing"
                         for name in GAIN_NAMES if name not in gains]
    return problems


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
            raise PresetError([f"{source}: {key}: not a dotted key"])
        node: Any = data
        for depth, part in enumerate(parts[:-1]):
            nxt = parts[depth + 1]
            if isinstance(node, list):
                node = node[int(part)]
                continue
            if part not in node:
                try:
                    node[part] = _default_at(parts[: depth + 1]) if nxt.isdigit() else {}
                except (KeyError, IndexError, ValueError, TypeError):
                    raise PresetError([f"{source}: {key}: unknown key"]) from None
            node = node[part]
        last = parts[-1]
        if isinstance(node, list):
            if not last.isdigit() or int(last) >= len(node):
                raise PresetError([f"{source}: {key}: index out of range (list of {len(node)})"])
            node[int(last)] = value
        elif isinstance(node, dict):
            node[last] = value
        else:
            raise PresetError([f"{source}: {key}: {'.'.join(parts[:-1])} is not a table"])
    return data


def preset_from_dict(data: Mapping[str, Any], source: str = "<preset>",
                     overrides: Mapping[str, Any] | None = None) -> Preset:
    """Validate raw TOML data (plus overrides) into a Preset, or raise PresetError.

    A preset file must hold the tables of REQUIRED_TABLES and every ADRC gain of both axes, so a
    typo never silently falls back to a default.
    """
    raw = apply_overrides(dict(data), overrides or {}, source)
    missing = _missing(raw, source)
    if missing:
        raise PresetError(missing)
    try:
        return Preset.model_validate(raw)
    except ValidationError as exc:
        raise PresetError(format_validation_error(exc, source)) from None


def loads(text: str, source: str = "<preset>", overrides: Mapping[str, Any] | None = None) -> Preset:
    """Parse and validate preset TOML text."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise PresetError([f"{source}: invalid TOML: {exc}"]) from None
    return preset_from_dict(data, source, overrides)


def load(path: str | Path, overrides: Mapping[str, Any] | None = None) -> Preset:
    """Read and validate a preset file."""
    path = Path(path)
    try:
        text = path.read_bytes().decode("utf-8")
    except OSError as exc:
        raise PresetError([f"{path}: cannot read: {exc.strerror or exc}"]) from None
    except UnicodeDecodeError:
        raise PresetError([f"{path}: invalid TOML: not UTF-8 text"]) from None
    return loads(text, str(path), overrides)


def to_dict(preset: Preset) -> dict[str, Any]:
    """The TOML-ready form of a preset (tuples as lists, unset optional keys left out)."""
    return preset.model_dump(mode="json", exclude_none=True)


def dumps(preset: Preset) -> str:
    """The TOML text of a preset; loads(dumps(p)) == p."""
    header = "# handeye preset. Reference: README.md; JSON Schema: `handeye-dashboard schema`.\n"
    return header + tomli_w.dumps(to_dict(preset))


def atomic_write_text(path: str | Path, text: str) -> None:
    """Write text so that ``path`` is either the old file or the whole new one, never half."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as handle:
            handle.write(text)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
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


def save(preset: Preset, path: str | Path) -> None:
    """Save a preset atomically."""
    atomic_write_text(path, dumps(preset))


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

    Returns (source label, preset).
    """
    path = Path(spec)
    if path.suffix == ".toml" and path.exists() or os.sep in spec:
        return str(path), load(path, overrides)
    stem = spec[:-5] if spec.endswith(".toml") else spec
    if presets_dir is not None:
        candidate = Path(presets_dir) / f"{stem}.toml"
        if candidate.exists():
            return str(candidate), load(candidate, overrides)
    if stem in builtin_names():
        return f"builtin:{stem}", load_builtin(stem, overrides)
    if path.exists():
        return str(path), load(path, overrides)
    raise PresetError([f"{spec}: unknown preset: not a file, and not a built-in "
                       f"({', '.join(builtin_names())})"])


def list_folder(folder: str | Path) -> list[Path]:
    """The preset files in a folder, sorted by name."""
    folder = Path(folder)
    return sorted(folder.glob("*.toml")) if folder.is_dir() else []


def parse_set_args(items: Iterable[str]) -> dict[str, Any]:
    """``["a.b=1", ...]`` from the command line into {"a.b": 1}; raises PresetError on a bad item."""
    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise PresetError([f"--set {item}: must be KEY=VALUE"])
        out[key.strip()] = parse_value(value.strip())
    return out
