"""`handeye-dashboard export PRESET --lang c --out DIR`: the preset's controller as C for a robot.

Writes DIR/handeye_controller.h and DIR/handeye_controller.c (handeye_core.export; see
docs/export.md). DIR is created when missing. A law without an export, an unknown --lang or a DIR
that cannot be written is one line and exit 2, before anything is written; each file is written
atomically, so a failed export leaves no half-written file.
"""

from __future__ import annotations

import argparse
import contextlib
import os
from pathlib import Path

from handeye_core import presets
from handeye_core.export import LANGUAGES, export
from handeye_core.files import check_output_folder
from handeye_core.law_table import digest

from app.cli.args import UsageError, writing
from app.cli.scaffold import add_preset_arguments, resolve_preset


def cmd_export(args: argparse.Namespace) -> int:
    """Write the controller of a preset as source code."""
    source, preset = resolve_preset(args)
    files = export(preset, args.lang, source)  # refuses an unsupported law before any write
    created = not os.path.lexists(args.out)  # False for a path no call can take: refused below
    out = check_output_folder("--out", args.out)  # export writes two files into a folder
    try:
        _write_all(out, files)
    except OSError:
        if created:  # a folder this export made, left empty by the failure: not left behind
            with contextlib.suppress(OSError):
                out.rmdir()
        raise
    print(f"preset: {source} ({preset.controller.kind}, digest {digest(preset)})")
    for name in files:
        print(f"wrote {out / name}")
    return 0


def _write_all(out: Path, files: dict[str, str]) -> None:
    """Every file or none: each is written and flushed to its temporary first (a full disk fails
    there, and every temporary is removed), and only then are they renamed into place."""
    with writing("--out", out), contextlib.ExitStack() as stack:
        for name, text in files.items():
            handle = stack.enter_context(presets.atomic_writer(out / name))
            handle.write(text)
            handle.flush()
            os.fsync(handle.fileno())


def add_export_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of `export`."""
    add_preset_arguments(parser)
    parser.add_argument("--lang", required=True, choices=LANGUAGES,
                        help="the language written: c (C99, <math.h> only)")
    parser.add_argument("--out", required=True, metavar="DIR",
                        help="the folder the files are written into (created if missing)")
