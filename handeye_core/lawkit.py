"""What a control law is made of, as pure data: its facts, its C slots, and the marks that say
which of its functions are compiled.

Every law is one module (handeye_core/laws/<kind>.py) that imports only this, ``section``,
``camera_params`` and other law modules, so loading a preset (which needs the law's parameter
model) imports no numba. Its compiled code is plain Python marked here: ``@kernel`` (or
``@kernel(inline=True)`` for a helper inlined into its caller) and, for a compiled function of the
loop it calls (``command.fed``), a :func:`compiled_name` placeholder. controllers/ (the compiled
layer) compiles the law once, when it is loaded: it binds every placeholder to the compiled
function it names and replaces every marked function of the module by ``njit(cache=True)`` of it,
so the module's own names then hold the compiled functions, as if they had been decorated with
jit.njit.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

#: The attribute that marks a law's function for compilation (its value: numba options).
KERNEL_MARK = "__handeye_kernel__"


@dataclass(frozen=True)
class LawFacts:
    """What callers need to know of one law, without its compiled code."""

    kind: str  # the controller.kind value
    # What the kernel dispatches on: its place in laws.LAWS. The built-in laws write theirs (0 to
    # 3: the order of the kinds in the schema and the dashboard, adrc first, the default); a new
    # law writes -1 and comes after them, in the order of its module's name.
    law_id: int
    table: str  # the preset table of its parameters ("controller" for adrc's x and y)
    label: str  # a few words for people: "adrc (eq. 12)"
    # The title of its table (the dashboard's folder, the schema's description; with axis gains,
    # "<title> of image axis x"); "" = the label.
    title: str = ""
    axis_gains: bool = False  # it reads controller.x / controller.y (one model each: at most one law)
    requires_gains: bool = False  # a preset file must spell out every gain of its axis tables
    calibration: bool = False  # it reads a camera calibration (controller.<kind>.calibration)
    # Its command needs nothing but the measured and target image positions (no camera model, no
    # hand position), so it runs outside the simulator: handeye_core.Controller, export --lang c.
    image_only: bool = False
    # The keys `tune` varies when none are given (dotted from the preset's root; ``*`` in place of
    # an axis ties x and y: controller.*.k0). Their ranges are the ``ui`` ranges of their fields.
    tune: tuple[str, ...] = ()
    # The fields (dotted, relative to ``table``) of its estimate of the image Jacobian, which the
    # margins scale (a factor on the estimate); () for a law without one.
    jacobian: tuple[str, ...] = ()
    # A few words on that estimate, for the margins' wording ("the start of the online estimate").
    jacobian_note: str = ""
    # The fields (dotted, relative to ``table``) of the input gain, per image axis x then y, of
    # its disturbance observer's model dp/dt = gain u + f (the trace's z3 column estimates f:
    # metrics.disturbance_gains); () for a law without one.
    observer_gain: tuple[str, ...] = ()

    @property
    def tunable(self) -> bool:
        """`tune` can vary its gains (it names the keys to vary)."""
        return bool(self.tune)


@dataclass(frozen=True)
class Slot:
    """One packed float: a model field (``what`` empty: named, united and explained by the field
    itself) or a value derived from fields (``what`` says how, ``sources`` from which)."""

    name: str  # dotted, relative to the law's table ("x.r")
    what: str = ""
    sources: tuple[str, ...] = ()  # the fields it is derived from (default: itself)

    @property
    def fields(self) -> tuple[str, ...]:
        """The model fields this float carries."""
        return self.sources or (self.name,)

    @property
    def direct(self) -> bool:
        """The float is the field's own value."""
        return not self.what


def axis_slots(axis: str, slots: tuple[Slot, ...]) -> tuple[Slot, ...]:
    """The slots of one axis's table: names and sources prefixed with ``axis.``."""
    return tuple(Slot(f"{axis}.{s.name}", s.what, tuple(f"{axis}.{f}" for f in s.sources))
                 for s in slots)


@dataclass(frozen=True)
class CTemplate:
    """A law's C: what each float of its ``pack()`` is (``SLOTS``, in order) and its C source
    (``LAW``: static ``reset`` and ``update`` with the signatures export/c_code.py calls, mirroring
    the compiled source line by line)."""

    SLOTS: tuple[Slot, ...]
    LAW: str


def kernel(fn: Callable | None = None, *, inline: bool = False) -> Any:
    """Mark a law's function for compilation (njit(cache=True), inlined into its callers when
    ``inline``); the function itself is returned unchanged until controllers/ compiles the law."""

    def mark(f: Callable) -> Callable:
        setattr(f, KERNEL_MARK, {"inline": "always"} if inline else {})
        return f

    return mark(fn) if fn is not None else mark


@dataclass(frozen=True)
class CompiledName:
    """A compiled function of the loop a law calls (``module`` under handeye_core, ``name``),
    bound in the law's module when controllers/ compiles it. Called before, it says so."""

    module: str
    name: str

    def __call__(self, *args: Any) -> Any:
        raise RuntimeError(f"handeye_core.{self.module}.{self.name} is bound when the law is "
                           "compiled: import handeye_core.controllers first")


def compiled_name(module: str, name: str) -> Any:
    """A placeholder for ``handeye_core.<module>.<name>`` (a compiled function of the loop)."""
    return CompiledName(module, name)
