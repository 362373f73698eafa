"""TOML presets: load with clear errors, dotted-key overrides, atomic save, built-in lookup.

A preset file is the TOML form of :class:`handeye_core.params.Preset`. Every problem is reported as
one line ``<source>: <dotted.key>: <rule> (got <value>)`` through :class:`PresetError`; an unknown
key is named with the closest known name (``controller.x.kO: unknown key (did you mean k0?)``).

Bounded by default: a preset file or upload larger than :data:`MAX_BYTES` or nested deeper than
:data:`MAX_NESTING` is refused with one line before it is parsed; only regular files are read
(a FIFO, a device or a directory is refused without blocking); an error shows at most
:data:`MAX_PROBLEMS` lines and cuts every echoed value to :data:`MAX_VALUE_CHARS` characters.

The package is split by job, lowest first: ``problems`` (problem lines of pydantic errors,
unknown keys, missing tables), ``bounds`` (size and nesting), ``overrides`` (dotted keys,
``--set``), ``codec`` (validate, load, dump) and ``store`` (built-ins, folders, saves). It
imports no compiled code: the law facts it needs come from the pure table in laws.py, so loading
a preset never imports numba. Everything public is re-exported here.
"""

from __future__ import annotations

from ..errors import MAX_PROBLEMS, MAX_VALUE_CHARS, PresetError, clip
from ..files import atomic_write_text, atomic_writer, remove_stale_temporaries
from .bounds import MAX_BYTES, MAX_NESTING, check_size, data_depth, nesting_depth, parse_toml
from .codec import (HEADER, dumps, load, loads, loads_bytes, preset_from_dict, read_preset_bytes,
                    to_dict)
from .overrides import apply_overrides, get_key, parse_set_args, parse_value
from .problems import REQUIRED_TABLES, format_validation_error, suggest
from .store import (BUILTIN_PACKAGE, DEFAULT_PRESET, builtin_names, builtin_text, list_folder,
                    load_builtin, resolve, safe_preset_path, save)

__all__ = [
    "BUILTIN_PACKAGE", "DEFAULT_PRESET", "HEADER", "MAX_BYTES", "MAX_NESTING", "MAX_PROBLEMS",
    "MAX_VALUE_CHARS", "REQUIRED_TABLES", "PresetError", "apply_overrides", "atomic_write_text",
    "atomic_writer", "builtin_names", "builtin_text", "check_size", "clip", "data_depth", "dumps",
    "format_validation_error", "get_key", "list_folder", "load", "load_builtin", "loads",
    "loads_bytes", "nesting_depth", "parse_set_args", "parse_toml", "parse_value", "preset_from_dict",
    "read_preset_bytes", "remove_stale_temporaries", "resolve", "safe_preset_path", "save",
    "suggest", "to_dict",
]
