"""Bounds of a preset document: its size and how deeply it nests, checked before parsing.

Bounded by default: a preset file or upload larger than :data:`MAX_BYTES` or nested deeper than
:data:`MAX_NESTING` is refused with one line before it is parsed (tomllib recurses on nested arrays
and inline tables, so a deep document must never reach it).
"""

from __future__ import annotations

import re
import tomllib
from collections.abc import Callable
from typing import Any

from ..errors import MAX_VALUE_CHARS, PresetError, clip

#: Largest preset file or upload, bytes (the shipped presets are about 2 kB).
MAX_BYTES = 1_000_000
#: Deepest nesting of tables, dotted keys, arrays and inline tables (a preset needs 5).
MAX_NESTING = 16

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


def data_depth(data: Any) -> int:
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


def too_deep(source: str) -> PresetError:
    return PresetError([f"{source}: nested too deeply for a preset (more than {MAX_NESTING} "
                        "levels of tables, keys and arrays)"])


def parse_toml(content: bytes | str, source: str, *, max_bytes: int = MAX_BYTES,
               max_nesting: int = MAX_NESTING, noun: str = "preset",
               error: Callable[[list[str]], Exception] = PresetError) -> dict[str, Any]:
    """The one bounded TOML parse of the product (presets, sessions, uploads): the size first,
    then UTF-8, then the nesting (:func:`nesting_depth`, a linear scan), and only then tomllib.
    Every refusal is ``error([one line])`` naming ``source`` and the ``noun``."""
    size = len(content) if isinstance(content, bytes) else len(content.encode("utf-8",
                                                                              "surrogatepass"))
    if size > max_bytes:
        raise error([f"{source}: too large for a {noun} ({size:,} bytes; the limit is "
                     f"{max_bytes:,})"])
    if isinstance(content, bytes):
        try:
            content = content.decode("utf-8")
        except UnicodeDecodeError:
            raise error([f"{source}: invalid TOML: not UTF-8 text"]) from None
    deep = error([f"{source}: nested too deeply for a {noun} (more than {max_nesting} levels of "
                  "tables, keys and arrays)"])
    if nesting_depth(content) > max_nesting:
        raise deep
    try:
        return tomllib.loads(content)
    except tomllib.TOMLDecodeError as exc:
        raise error([f"{source}: invalid TOML: {clip(str(exc), 2 * MAX_VALUE_CHARS)}"]) from None
    except RecursionError:  # nesting_depth is an upper bound; this is a second line of defence
        raise deep from None
