"""One scaffold for the subcommands: preset arguments, preset resolution and long jobs.

- :func:`add_preset_arguments` declares the preset argument(s) with ``--set`` and
  ``--presets-dir`` (and, if asked, ``--duration`` / ``--seed`` as shortcuts of two ``--set``),
  the same way for every command that takes presets.
- :func:`resolve_preset` / :func:`resolve_presets` load them with those overrides: one place where
  a preset named on the command line becomes a validated :class:`~handeye_core.params.Preset`
  (bad input raises ``PresetError``; ``main`` prints its lines and exits 2).
- :func:`long_job` is the frame of a long job (sweep, tune, study): the cluster arguments checked,
  a banner, Ctrl-C turned into a flag the job polls (it stops and still writes what it has), the
  executor opened and closed, and a throttled progress line on stderr.
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from handeye_core import presets
from handeye_core.params import Preset

from app.cli.args import number
from app.runtime.cluster import check_cluster_arguments, open_executor

PROGRESS_EVERY_S = 0.25  # the progress line is redrawn at most this often


# -- preset arguments --------------------------------------------------------------------------------
def add_preset_arguments(p: argparse.ArgumentParser, *, many: str | None = None,
                         what: str = "a preset file or a built-in name",
                         set_help: str = "override a preset key by its dotted path, e.g. "
                                         "controller.x.k0=80",
                         shortcuts: bool = False) -> None:
    """The preset positional (``preset``, or ``presets`` with ``many`` = "+" or "*" as its
    nargs), ``--set KEY=VALUE`` (repeatable) and ``--presets-dir``; with ``shortcuts``,
    ``--duration S`` and ``--seed N`` (scenario.duration_s and noise.seed)."""
    if many:
        p.add_argument("presets", nargs=many, metavar="PRESET", help=what)
    else:
        p.add_argument("preset", help=what)
    if shortcuts:
        p.add_argument("--duration", type=number(gt=0), metavar="S",
                       help="override scenario.duration_s (s)")
        p.add_argument("--seed", type=number(int, ge=0), help="override noise.seed")
        p.set_defaults(preset_shortcuts=True)  # elsewhere --duration means something else
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help=set_help)
    p.add_argument("--presets-dir", help="folder searched for preset names before the built-ins")


def overrides(args: argparse.Namespace) -> dict[str, Any]:
    """The dotted-key overrides given by ``--set`` (and the ``--duration`` / ``--seed``
    shortcuts where the command has them)."""
    out = presets.parse_set_args(getattr(args, "set", None) or [])
    if getattr(args, "preset_shortcuts", False):
        if args.duration is not None:
            out["scenario.duration_s"] = args.duration
        if args.seed is not None:
            out["noise.seed"] = args.seed
    return out


def resolve_preset(args: argparse.Namespace, spec: str | None = None,
                   over: dict[str, Any] | None = None) -> tuple[str, Preset]:
    """(source, preset) of ``spec`` (default: ``args.preset``) with the command's overrides."""
    spec = args.preset if spec is None else spec
    return presets.resolve(spec, args.presets_dir, overrides(args) if over is None else over)


def resolve_presets(args: argparse.Namespace) -> list[tuple[str, str, Preset]]:
    """(name, source, preset) of every ``args.presets``, each with the same overrides; the name
    is a file's stem or the built-in name."""
    over = overrides(args)
    out = []
    for spec in args.presets:
        source, preset = resolve_preset(args, spec, over)
        out.append((Path(spec).stem if spec.endswith(".toml") else spec, source, preset))
    return out


# -- long jobs -----------------------------------------------------------------------------------------
def progress_bar(fraction: float, width: int = 24) -> str:
    """``[######..........]`` for a fraction in [0, 1]."""
    n = int(round(max(0.0, min(1.0, fraction)) * width))
    return "[" + "#" * n + "." * (width - n) + "]"


@contextmanager
def ctrl_c_flag() -> Iterator[Callable[[], bool]]:
    """While inside, Ctrl-C sets a flag (read by the returned function) instead of raising."""
    hit = {"yes": False}

    def handler(signum, frame) -> None:  # noqa: ANN001
        hit["yes"] = True

    try:
        previous = signal.signal(signal.SIGINT, handler)
    except ValueError:  # not the main thread: no handler, no flag
        yield lambda: False
        return
    try:
        yield lambda: hit["yes"]
    finally:
        signal.signal(signal.SIGINT, previous)


@dataclass
class LongJob:
    """What a long job is handed: the executor (None: this process), the Ctrl-C flag and the
    progress line."""

    executor: Any
    interrupted: Callable[[], bool]
    started: float = field(default_factory=time.perf_counter)  # perf_counter at the start, s

    @property
    def elapsed_s(self) -> float:
        return time.perf_counter() - self.started

    def progress(self, line: Callable[..., str],
                 every_s: float = PROGRESS_EVERY_S) -> Callable[..., bool]:
        """A progress callback printing ``line(*args)`` at most every ``every_s`` on stderr; it
        returns True (stop) once Ctrl-C was pressed."""
        last = [-math.inf]

        def report(*args: object) -> bool:
            now = time.perf_counter()
            stop = self.interrupted()
            if now - last[0] >= every_s or stop:
                last[0] = now
                print(f"\r{line(*args)}", end="", file=sys.stderr, flush=True)
            return stop

        return report

    def runs_progress(self, total: int) -> Callable[[float], bool]:
        """The progress callback of a job of ``total`` runs, given the fraction done."""
        return self.progress(lambda f: f"{progress_bar(f)} {int(round(f * total))}/{total} runs  "
                                       f"{self.elapsed_s:6.1f} s")


def check_job_arguments(args: argparse.Namespace) -> None:
    """Refuse bad cluster arguments (PresetError, one line each) before any work is done."""
    problems = check_cluster_arguments(args)
    if problems:
        raise presets.PresetError(problems)


@contextmanager
def long_job(args: argparse.Namespace, command: str, banner: str) -> Iterator[LongJob]:
    """The frame of a long job: check the cluster arguments (PresetError with their problems),
    print ``banner``, then, with Ctrl-C only setting a flag from before the cluster starts until
    it has closed (a Ctrl-C while --workers starts is not a traceback; while connecting to
    --scheduler it stops the command at once, exit 130), open the executor and
    say where the job runs. The job writes its results inside, before the cluster closes, so a
    second Ctrl-C cannot lose them."""
    check_job_arguments(args)
    print(banner, file=sys.stderr)
    with ctrl_c_flag() as interrupted, open_executor(args.workers, args.scheduler,
                                                     interrupted) as executor:
        if executor is not None:
            print(f"{command} on {executor.description}", file=sys.stderr)
        yield LongJob(executor, interrupted)
