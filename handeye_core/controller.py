"""A tuned controller in your own loop: one step per camera frame, the kernel's compiled law.

    ctl = Controller.from_preset("my-gains")     # a preset name or path, as the CLI resolves it
    ctl.reset(pm)                                 # at rest on the first measurement, px
    while running:
        u_x, u_y = ctl.step(pm, target)           # px in, mm/s out on the two driven axes

``step`` calls the same numba-compiled ``reset`` and ``update`` of laws/<kind>.py that the
simulation kernel calls at every frame (through controllers.LawRunner), with the substeps of the
preset, so the commands equal a simulated run's bit for bit when given its measurements. Only laws
whose command needs nothing but the measured and target image positions run here (the fact
``image_only`` of laws.py: ADRC and LADRC); the IBVS laws need the camera model and the hand.

The law's discretisation assumes one step per frame period (``frame_dt_s``): step at that rate.

Limits (anti-windup): ``step`` applies the preset's robot.speed_limit_mm_s, and the limits given
by :meth:`Controller.set_limits` (a speed limit of your robot, the bounds its workspace leaves
each axis this frame), through the loop's command limits (command.py), and feeds the law the
applied command, as the simulation does (controller.feed_applied). If your robot clips or
rejects a command on its own, tell the law what it really did with :meth:`Controller.applied`.
Stop the robot on any exception.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from . import law_table
from .controllers import LawRunner
from .errors import PresetError, clip
from .frame import control
from .laws import IMAGE_ONLY_KINDS, facts
from .params import Preset
from .presets import resolve


class ControllerError(ValueError):
    """A step the controller refuses: no reset yet, a non-finite input, or a diverged command."""


def check_supported(preset: Preset, source: str = "<preset>") -> None:
    """Raise PresetError (one line) unless the preset's law runs on image positions alone."""
    kind = preset.controller.kind
    if not facts(kind).image_only:
        kinds = ", ".join(IMAGE_ONLY_KINDS)
        raise PresetError([f"{source}: controller.kind = {kind!r} cannot run outside the "
                           f"simulator (it needs the camera model and the hand's position); "
                           f"supported: {kinds}"])


def _number(name: str, v: object) -> float:
    """v as a float: a real number (int, float, a numpy scalar), never a bool or a string."""
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, (numbers.Real, np.floating,
                                                             np.integer)):
        raise ControllerError(f"{name} must hold numbers, got {v!r}")
    try:
        return float(v)
    except OverflowError:  # an int beyond the largest double
        raise ControllerError(f"{name} must be finite, got {clip(repr(v), 40)}") from None


def _pair(name: str, value: Sequence[float]) -> tuple[float, float]:
    """Two finite numbers (x, y), or ControllerError naming what is wrong."""
    if isinstance(value, (str, bytes)) or not hasattr(value, "__len__") or len(value) != 2:
        raise ControllerError(f"{name} must be two numbers (x, y), got {clip(repr(value), 80)}")
    x, y = (_number(name, v) for v in value)
    if not (math.isfinite(x) and math.isfinite(y)):
        raise ControllerError(f"{name} must be finite, got ({x}, {y}): no command")
    return x, y


class Controller:
    """The law of one preset, stepped once per camera frame on measured and target positions."""

    def __init__(self, preset: Preset, source: str = "<preset>"):
        check_supported(preset, source)
        self.preset = preset
        self.source = source
        self.kind = preset.controller.kind
        self.digest = law_table.digest(preset)  # what `export --lang c` writes in its comment
        self._law = LawRunner(preset)
        self._feed = 1.0 if preset.controller.feed_applied else 0.0
        self._default_limits()
        self._ready = False
        self._fresh = False  # reset without a target: the first step restarts with its target
        self._rest = (0.0, 0.0)

    @classmethod
    def from_preset(cls, spec: str | Path, presets_dir: str | Path | None = None,
                    overrides: Mapping[str, Any] | None = None) -> Controller:
        """The controller of a preset file, a name in ``presets_dir`` or a built-in name (as
        ``handeye-dashboard run`` resolves it), with optional ``--set``-style overrides."""
        if overrides is not None and not isinstance(overrides, Mapping):
            raise PresetError([f"overrides must map dotted keys to values (as --set does), "
                               f"got a {type(overrides).__name__}: {clip(repr(overrides), 80)}"])
        source, preset = resolve(str(spec), presets_dir, overrides)
        return cls(preset, source)

    @property
    def frame_dt_s(self) -> float:
        """The frame period the law is discretised for: call step() at this period, s."""
        return self._law.fdt

    @property
    def substeps(self) -> int:
        """Euler substeps of the law per step (controller.substeps)."""
        return self._law.n

    def reset(self, pm: Sequence[float], target: Sequence[float] | None = None) -> None:
        """Start at rest on the measurement pm (px), as the simulation does at its first frame.
        A refused reset (ControllerError: not two finite numbers) leaves the controller not
        reset, as the exported C does: step refuses until a good reset.

        The LADRC's feed-forward remembers the target: without ``target`` the first step starts
        it on that step's target (what the kernel does, where the first frame resets the law).
        """
        try:
            mx, my = _pair("pm", pm)
            rx, ry = (mx, my) if target is None else _pair("target", target)
        except ControllerError:
            self._ready = False  # as the C's reset: a refused reset leaves nothing to step on
            raise
        self._law.reset(mx, my, rx, ry, 0.0, 0.0, 0.0)
        self._rest, self._fresh, self._ready = (mx, my), target is None, True
        self._default_limits()

    def _default_limits(self) -> None:
        """The preset's limits (as the exported C's reset sets them): robot.speed_limit_mm_s
        when the law is fed the applied command (controller.feed_applied), no bounds."""
        limit = self.preset.robot.speed_limit_mm_s
        self._speed = limit if limit > 0.0 and self._feed else math.inf
        self._bounds = (-math.inf, math.inf, -math.inf, math.inf)

    def step(self, pm: Sequence[float], target: Sequence[float]) -> tuple[float, float]:
        """One camera frame: the measurement pm and the target (px) in, the command (u_x, u_y)
        mm/s on the two driven robot axes out. A refused step (ControllerError) leaves the state
        as it was; a non-finite command also needs a reset() before the next step."""
        if not self._ready:
            raise ControllerError("reset(pm) the controller before its first step")
        mx, my = _pair("pm", pm)
        rx, ry = _pair("target", target)
        law = self._law
        before = law.c.copy()
        if self._fresh:
            law.reset(*self._rest, rx, ry, 0.0, 0.0, 0.0)
        lim = (self._speed, *self._bounds, self._feed)
        ux, uy, _, _ = control(law.law.law_id, law.c, law.p, law.cam, lim, False, mx, my, rx, ry,
                               0.0, 0.0, 0.0, law.ix, law.iy, law.fdt, law.h, law.n, law.z)
        if not (math.isfinite(ux) and math.isfinite(uy)):
            law.c[:] = before  # the state as it was before the step, as the C leaves it
            self._ready = False
            raise ControllerError(f"the command is not finite (u = {ux}, {uy}): the law "
                                  f"diverged; stop the robot and reset(pm)")
        self._fresh = False
        return ux, uy

    def set_limits(self, speed_mm_s: float | None = None,
                   bounds_mm_s: Sequence[float] | None = None) -> None:
        """Limits of the commands from the next step on, until the next reset (mm/s):
        ``speed_mm_s`` cuts |u| (with the preset's robot.speed_limit_mm_s, the lower of the two;
        None: the preset's alone); ``bounds_mm_s`` = (lo_x, hi_x, lo_y, hi_y) bounds each axis's
        command, lo <= 0 <= hi (what a workspace face leaves this frame: (face - hand) / frame
        period; None: none). They cut the command even with controller.feed_applied false; the
        law is then not told. The exported C's handeye_controller_set_limits is the same."""
        if speed_mm_s is not None and not (speed_mm_s > 0.0):
            raise ControllerError(f"speed_mm_s must be > 0, got {speed_mm_s!r}")
        limit = self.preset.robot.speed_limit_mm_s
        speeds = [v for v in (limit if limit > 0.0 else None, speed_mm_s) if v is not None]
        self._speed = min(speeds) if speeds else math.inf
        if bounds_mm_s is None:
            self._bounds = (-math.inf, math.inf, -math.inf, math.inf)
            return
        try:
            lo_x, hi_x, lo_y, hi_y = (float(v) for v in bounds_mm_s)
        except (TypeError, ValueError):
            raise ControllerError(f"bounds_mm_s must be four numbers (lo_x, hi_x, lo_y, hi_y) "
                                  f"mm/s, got {bounds_mm_s!r}") from None
        if math.isnan(lo_x + hi_x + lo_y + hi_y) or not (lo_x <= 0.0 <= hi_x and lo_y <= 0.0 <= hi_y):
            raise ControllerError(f"bounds_mm_s must hold lo <= 0 <= hi on both axes, got "
                                  f"{bounds_mm_s!r}")
        self._bounds = (lo_x, hi_x, lo_y, hi_y)

    def applied(self, u: Sequence[float]) -> None:
        """Tell the law the command (mm/s) your robot really applied after the last step (its
        own clip, a rejection: (0, 0)): its observer integrates that from the next step on, as
        the anti-windup does with the limits it knows (ignored with controller.feed_applied
        false, and by laws that do not feed their command back)."""
        if not self._ready:
            raise ControllerError("reset(pm) the controller before telling it what was applied")
        ux, uy = _pair("u", u)
        names = self._law.law.STATE  # a law that integrates its u names it u_x, u_y
        if self._feed and "u_x" in names:
            self._law.c[names.index("u_x")], self._law.c[names.index("u_y")] = ux, uy

    @property
    def state(self) -> dict[str, float]:
        """The law's state by name (laws/<kind>.py STATE: z1_x, z2_x, ... px, px/s, mm/s)."""
        return self._law.state

    def __repr__(self) -> str:
        return (f"Controller({self.source!r}, kind={self.kind!r}, substeps={self.substeps}, "
                f"frame_dt_s={self.frame_dt_s}, digest={self.digest!r})")
