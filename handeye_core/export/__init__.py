"""A preset's controller as code for a robot: ``export(preset, "c")`` gives {file name: text}.

Supported: the laws of the registry that run on image positions alone (laws.py ``image_only``)
and have a C template (``Law.c``). Anything else is refused with one line naming what is
supported (PresetError).
"""

from __future__ import annotations

from ..controller import check_supported
from ..errors import PresetError, Problem
from ..laws import IMAGE_ONLY_KINDS
from ..params import Preset
from ..controllers import CONTROLLERS
from .c_code import HEADER, SOURCE, generate

LANGUAGES: tuple[str, ...] = ("c",)


def exportable_kinds() -> tuple[str, ...]:
    """The controller kinds `export --lang c` writes, in registry order."""
    return tuple(kind for kind in IMAGE_ONLY_KINDS if CONTROLLERS[kind].c is not None)


def check_exportable(preset: Preset, source: str = "<preset>") -> None:
    """Raise PresetError (one line) unless the preset's law can be exported."""
    check_supported(preset, source)
    kind = preset.controller.kind
    if CONTROLLERS[kind].c is None:
        raise PresetError([f"{source}: controller.kind = {kind!r} has no C template yet; "
                           f"export --lang c writes: {', '.join(exportable_kinds())}"])


def export(preset: Preset, lang: str = "c", source: str = "<preset>") -> dict[str, str]:
    """The controller of ``preset`` in language ``lang``: {file name: text}."""
    if lang not in LANGUAGES:
        raise PresetError([Problem("lang", lang, f"not a language export writes "
                                   f"({', '.join(LANGUAGES)})", "--lang")])
    check_exportable(preset, source)
    return generate(preset, source)


__all__ = ["HEADER", "LANGUAGES", "SOURCE", "check_exportable", "export", "exportable_kinds"]
