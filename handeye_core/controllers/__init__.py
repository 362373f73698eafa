"""The control laws behind one interface, and the registry from ``controller.kind`` to a law.

Every law is a module of laws/ (``laws/<kind>.py``), which holds, in one place:
- its facts (``FACTS``, lawkit.LawFacts: kind, kernel id, preset table, flags, the keys tune
  varies);
- its parameter model (``MODEL``, the pydantic model, the single source of truth for fields,
  units and ranges) and ``pack(preset)``: those parameters as the flat float vector the compiled
  kernel reads (at most ``N_PARAMS`` floats);
- its state layout (``STATE``: names of the first slots of the member's controller state row,
  at most ``N_STATE``) and ``TRACE``: what the six trace columns z1_x .. z3_y hold for it;
- ``reset`` and ``update``: plain Python marked ``@lawkit.kernel``, compiled here
  (:func:`compile_law`) and called by the kernel's closed-loop step (kernel.py) at every camera
  frame;
- its C template (``C``: lawkit.CTemplate, or None for a law export does not write), and
  optionally ``stepping(preset)``: how its observer is stepped, in words (default "Euler").

``CONTROLLERS`` maps a kind to its :class:`Law`; nothing else branches on the kind's string. The
laws are compiled in the order of laws.LAWS. The kernel dispatches on ``Law.law_id`` (a law's
position in laws.LAWS) through ``reset_law`` and ``update_law``, which are built here from
``_LAWS`` at import: kernel.py names no law. Adding a law is one module, laws/<kind>.py
(docs/architecture.md, "Adding things").
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from types import FunctionType, ModuleType
from typing import Any

from ..lawkit import KERNEL_MARK, CompiledName, LawFacts
from ..laws import FACTS, LAWS, MODULES
from ..params import Preset

N_PARAMS = 40  # floats of a law's packed parameters
N_STATE = 16  # floats of a law's state


@dataclass(frozen=True)
class Law:
    """One control law: its kind, kernel id, parameter model, state layout and compiled step.

    The registry's laws are built with :meth:`from_facts`, so their kind, id, table and flags are
    those of the pure table laws.py (never written twice); the plain constructor stays for a law
    outside the table (tests build a marker law).
    """

    kind: str  # the controller.kind value
    law_id: int  # what the kernel dispatches on
    table: str  # the preset table of its parameters ("controller" for adrc's x and y)
    model: type  # its pydantic parameter model (laws/<kind>.py's MODEL)
    pack: Callable[[Preset], list[float]]  # its parameters as the kernel reads them
    STATE: tuple[str, ...]  # names of its state slots
    TRACE: tuple[str, str, str, str, str, str]  # meaning of z1_x, z2_x, z3_x, z1_y, z2_y, z3_y
    reset: Callable  # numba: reset(c, p, mx, my, rx, ry, wx, wy, wz, ix, iy)
    update: Callable  # numba: update(c, p, cam, rx, ry, mx, my, wx, wy, wz, ix, iy, fdt, h, n, z,
    #                  lim) -> the law's command; lim: command.py's limits of the frame
    requires_gains: bool = False  # a preset file must spell out every gain of its axis tables
    axis_gains: bool = False  # it reads controller.x / controller.y (one model each)
    calibration: bool = False  # it reads a camera calibration (controller.<kind>.calibration)
    image_only: bool = False  # it runs on image positions alone (laws.LawFacts.image_only)
    tune: tuple[str, ...] = ()  # the keys tune varies when none are given (laws.LawFacts.tune)
    jacobian: tuple[str, ...] = ()  # its Jacobian estimate's fields (laws.LawFacts.jacobian)
    c: Any = None  # its C template (lawkit.CTemplate: SLOTS and LAW), None: not exported
    # How its observer is stepped, in words, for a preset (the C export's banner); None: "Euler".
    stepping: Callable[[Preset], str] | None = None

    @classmethod
    def from_facts(cls, facts: LawFacts, model: type, pack: Callable[[Preset], list[float]],
                   STATE: tuple[str, ...], TRACE: tuple[str, str, str, str, str, str],
                   reset: Callable, update: Callable, c: Any = None,
                   stepping: Callable[[Preset], str] | None = None) -> Law:
        """The law of one row of laws.LAWS, with its model, compiled code and C template."""
        return cls(facts.kind, facts.law_id, facts.table, model, pack, STATE, TRACE, reset,
                   update, requires_gains=facts.requires_gains, axis_gains=facts.axis_gains,
                   calibration=facts.calibration, image_only=facts.image_only, tune=facts.tune,
                   jacobian=facts.jacobian, c=c, stepping=stepping)

    @property
    def tunable(self) -> bool:
        """`tune` can vary its gains (it names the keys to vary)."""
        return bool(self.tune)


#: The attribute set on a law module once its marked functions are compiled.
_COMPILED = "__handeye_compiled__"


def _compile_module(module: ModuleType) -> None:
    """Compile a module of laws/ in place, once (see :func:`compile_law`)."""
    from ..jit import njit

    if getattr(module, _COMPILED, False):
        return
    setattr(module, _COMPILED, True)
    for name, value in list(vars(module).items()):
        if isinstance(value, CompiledName):
            target = importlib.import_module(f"{__package__.rpartition('.')[0]}.{value.module}")
            setattr(module, name, getattr(target, value.name))
        elif isinstance(value, FunctionType) and hasattr(value, KERNEL_MARK) \
                and value.__module__ != module.__name__:
            # a marked function imported from another law module (ibvs.feedforward): that
            # module's one compiled function, so each is compiled (and cached) once
            other = importlib.import_module(value.__module__)
            _compile_module(other)
            setattr(module, name, getattr(other, value.__name__))
    for name, value in list(vars(module).items()):
        options = getattr(value, KERNEL_MARK, None) if isinstance(value, FunctionType) else None
        if options is not None and value.__module__ == module.__name__:
            setattr(module, name, njit(cache=True, **options)(value))


def compile_law(module: ModuleType) -> Law:
    """The law of a module of laws/ (see lawkit.py), compiled: each of its lawkit.compiled_name
    placeholders bound to the compiled function it names, each marked function it imports from
    another law module bound to that module's compiled one, then each function marked with
    lawkit.kernel replaced, in the module, by njit(cache=True) of it (so its calls between them
    reach the compiled functions, and numba caches them by their file as any module-level
    function). A module is compiled once, however many laws import from it."""
    _compile_module(module)
    facts = FACTS[module.FACTS.kind]
    return Law.from_facts(facts, module.MODEL, module.pack, module.STATE, module.TRACE,
                          module.reset, module.update, c=getattr(module, "C", None),
                          stepping=getattr(module, "stepping", None))


# Every law of the table, in its order.
_LAWS: tuple[Law, ...] = tuple(compile_law(MODULES[facts.kind]) for facts in LAWS)
CONTROLLERS: dict[str, Law] = {law.kind: law for law in _LAWS}
assert [law.law_id for law in _LAWS] == list(range(len(_LAWS))), "law ids are the registry order"


# -- the kernel's dispatch, derived from the registry ------------------------------------------------
# numba cannot index a tuple of functions by a runtime value without its experimental first-class
# function types (calls through pointers), so the dispatch is a chain of small compiled closures,
# one per law: each tests its law id and else calls the rest; the last one is the fallback. The
# chain is inlined at numba IR level (inline="always"), so the kernel's frame loop holds a plain
# if/elif over the law ids, as if written by hand, each branch calling that law's compiled update.
# The chain is built twice, once per signature (reset, update): one builder over ``*args`` would
# be the same rule once, but numba refuses to inline a closure called with *args (tried, 0.68.1).
#
# Caching: numba keys a closure's cache entry by its pickled cells, and a pickled dispatcher carries
# a random per-process uuid, so a closure could never be loaded back from the cache (each process
# would add an entry). They are therefore not cached themselves (no cache=True): they only exist
# inlined into the kernel's module-level functions, which are cached whole, closures included
# (a second process loads the kernel without compiling; tests/test_kernel.py checks it). jit.py
# names the cache folder by a digest of kernel.py, controllers/*.py and laws/*.py, so a change of
# this registry or of a law compiles the kernel afresh.
def dispatch_reset(laws: tuple[Law, ...]) -> Callable:
    """reset_law(law_id, c, p, mx, my, rx, ry, wx, wy, wz, ix, iy): laws[law_id].reset."""
    from ..jit import njit

    law_id, reset = laws[0].law_id, laws[0].reset
    if len(laws) == 1:
        @njit(inline="always")
        def only(law, c, p, mx, my, rx, ry, wx, wy, wz, ix, iy):
            reset(c, p, mx, my, rx, ry, wx, wy, wz, ix, iy)

        return only
    rest = dispatch_reset(laws[1:])

    @njit(inline="always")
    def one(law, c, p, mx, my, rx, ry, wx, wy, wz, ix, iy):
        if law == law_id:
            reset(c, p, mx, my, rx, ry, wx, wy, wz, ix, iy)
        else:
            rest(law, c, p, mx, my, rx, ry, wx, wy, wz, ix, iy)

    return one


def dispatch_update(laws: tuple[Law, ...]) -> Callable:
    """update_law(law_id, c, p, cam, rx, ry, mx, my, wx, wy, wz, ix, iy, fdt, h, n, z, lim):
    laws[law_id].update, returning its command (ux, uy) mm/s."""
    from ..jit import njit

    law_id, update = laws[0].law_id, laws[0].update
    if len(laws) == 1:
        @njit(inline="always")
        def only(law, c, p, cam, rx, ry, mx, my, wx, wy, wz, ix, iy, fdt, h, n, z, lim):
            return update(c, p, cam, rx, ry, mx, my, wx, wy, wz, ix, iy, fdt, h, n, z, lim)

        return only
    rest = dispatch_update(laws[1:])

    @njit(inline="always")
    def one(law, c, p, cam, rx, ry, mx, my, wx, wy, wz, ix, iy, fdt, h, n, z, lim):
        if law == law_id:
            return update(c, p, cam, rx, ry, mx, my, wx, wy, wz, ix, iy, fdt, h, n, z, lim)
        return rest(law, c, p, cam, rx, ry, mx, my, wx, wy, wz, ix, iy, fdt, h, n, z, lim)

    return one


reset_law = dispatch_reset(_LAWS)
update_law = dispatch_update(_LAWS)


# -- one law only, when the kernel is compiled for it --------------------------------------------
# The kernel's single-run entry (kernel.advance_one) is compiled per law: its law id is a numba
# literal there, and these two pick that law's reset / update at typing time, so the other laws
# are never typed nor compiled (a cold start compiles one law, not all of them). With a plain
# int64 law id they are the dispatch chain above, unchanged.
def law_reset(law, c, p, mx, my, rx, ry, wx, wy, wz, ix, iy):
    """laws[law].reset(...): the dispatch chain (in compiled code, a literal law calls its own)."""
    reset_law(law, c, p, mx, my, rx, ry, wx, wy, wz, ix, iy)


def law_update(law, c, p, cam, rx, ry, mx, my, wx, wy, wz, ix, iy, fdt, h, n, z, lim):
    """laws[law].update(...) -> (ux, uy) mm/s: the dispatch chain (in compiled code, a literal
    law calls its own)."""
    return update_law(law, c, p, cam, rx, ry, mx, my, wx, wy, wz, ix, iy, fdt, h, n, z, lim)


def _register_law_overloads() -> None:
    from ..jit import overload, types

    @overload(law_reset, inline="always", prefer_literal=True)
    def _reset(law, c, p, mx, my, rx, ry, wx, wy, wz, ix, iy):
        if isinstance(law, types.IntegerLiteral):
            one = _LAWS[law.literal_value].reset

            def impl(law, c, p, mx, my, rx, ry, wx, wy, wz, ix, iy):
                one(c, p, mx, my, rx, ry, wx, wy, wz, ix, iy)
            return impl

        def chain(law, c, p, mx, my, rx, ry, wx, wy, wz, ix, iy):
            reset_law(law, c, p, mx, my, rx, ry, wx, wy, wz, ix, iy)
        return chain

    @overload(law_update, inline="always", prefer_literal=True)
    def _update(law, c, p, cam, rx, ry, mx, my, wx, wy, wz, ix, iy, fdt, h, n, z, lim):
        if isinstance(law, types.IntegerLiteral):
            one = _LAWS[law.literal_value].update

            def impl(law, c, p, cam, rx, ry, mx, my, wx, wy, wz, ix, iy, fdt, h, n, z, lim):
                return one(c, p, cam, rx, ry, mx, my, wx, wy, wz, ix, iy, fdt, h, n, z, lim)
            return impl

        def chain(law, c, p, cam, rx, ry, mx, my, wx, wy, wz, ix, iy, fdt, h, n, z, lim):
            return update_law(law, c, p, cam, rx, ry, mx, my, wx, wy, wz, ix, iy, fdt, h, n, z, lim)
        return chain


_register_law_overloads()


def controller_for(kind: str) -> Law:
    """The law a controller.kind names."""
    return CONTROLLERS[kind]


def law_module(kind: str) -> ModuleType:
    """The module of the law a controller.kind names (laws/<kind>.py), compiled: its marked
    functions are numba's (its helpers, such as adrc.fal or ladrc.Axis, step the compiled code)."""
    return MODULES[controller_for(kind).kind]


class LawRunner:
    """One law stepped on its own, outside the closed loop (tests, tools): the same compiled
    reset and update the kernel calls, on a state row of this object."""

    def __init__(self, preset: Preset):
        import numpy as np

        self.c = np.zeros(N_STATE)
        self.z = np.zeros(6)
        self.law = controller_for(preset.controller.kind)
        self.set_params(preset)

    def set_params(self, preset: Preset) -> None:
        """Use this preset's law parameters from the next update on, keeping the state (a new
        kind keeps it too: call reset to start that law at rest)."""
        import numpy as np

        from ..camera import Camera
        from ..params import AXIS_INDEX

        self.law = controller_for(preset.controller.kind)
        cam = Camera.from_params(preset.camera)
        self.cam = np.concatenate([cam.R.ravel(), cam.t, [cam.fx, cam.fy]])
        self.p = np.zeros(N_PARAMS)
        packed = self.law.pack(preset)
        self.p[:len(packed)] = packed
        self.ix, self.iy = (AXIS_INDEX[a] for a in preset.robot.axis_map)
        self.fdt = preset.frame_dt_s
        self.n = preset.controller.substeps
        self.h = self.fdt / self.n

    def reset(self, mx: float, my: float, rx: float, ry: float, wx: float, wy: float,
              wz: float) -> None:
        self.law.reset(self.c, self.p, mx, my, rx, ry, wx, wy, wz, self.ix, self.iy)

    def update(self, rx: float, ry: float, mx: float, my: float, wx: float, wy: float,
               wz: float, lim: tuple | None = None) -> tuple[float, float]:
        """The law's command (mm/s) of one frame; lim: command.py's limits of the frame (default
        none, the law's own command fed back)."""
        if lim is None:
            from ..command import unlimited

            lim = unlimited()
        return self.law.update(self.c, self.p, self.cam, rx, ry, mx, my, wx, wy, wz, self.ix,
                               self.iy, self.fdt, self.h, self.n, self.z, lim)

    @property
    def state(self) -> dict[str, float]:
        """The law's state by name (its STATE layout)."""
        return dict(zip(self.law.STATE, self.c[:len(self.law.STATE)].tolist()))
