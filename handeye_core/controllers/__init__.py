"""The control laws behind one interface, and the registry from ``controller.kind`` to a law.

A law is a module here (adrc, ibvs, broyden, ladrc) holding, in one place:
- its parameter model (a reference to the pydantic model in params.py, the single source of
  truth for fields, units and ranges) and ``pack(preset)``: those parameters as the flat float
  vector the compiled kernel reads (at most ``N_PARAMS`` floats);
- its state layout (``STATE``: names of the first slots of the member's controller state row,
  at most ``N_STATE``) and ``TRACE``: what the six trace columns z1_x .. z3_y hold for it;
- ``reset`` and ``update``: numba-compiled functions over that state row, called by the kernel's
  closed-loop step (kernel.py) at every camera frame.

``CONTROLLERS`` maps a kind to its :class:`Controller`; nothing else branches on the kind's
string (the kernel dispatches on ``Controller.law_id``). Adding a law is one module plus one line
in ``_LAWS`` (and the kind in params.ControllerParams, where its table is defined).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from ..params import Preset

N_PARAMS = 40  # floats of a law's packed parameters
N_STATE = 16  # floats of a law's state


@dataclass(frozen=True)
class Controller:
    """One control law: its kind, kernel id, parameter model, state layout and compiled step."""

    kind: str  # the controller.kind value
    law_id: int  # what the kernel dispatches on
    table: str  # the preset table of its parameters ("controller" for adrc's x and y)
    model: type  # its pydantic parameter model (params.py)
    pack: Callable[[Preset], list[float]]  # its parameters as the kernel reads them
    STATE: tuple[str, ...]  # names of its state slots
    TRACE: tuple[str, str, str, str, str, str]  # meaning of z1_x, z2_x, z3_x, z1_y, z2_y, z3_y
    reset: Callable  # numba: reset(c, p, mx, my, rx, ry, wx, wy, wz, ix, iy)
    update: Callable  # numba: update(c, p, cam, rx, ry, mx, my, wx, wy, wz, ix, iy, fdt, h, n, z)
    requires_gains: bool = False  # a preset file must spell out every ADRC gain of both axes


from . import adrc, broyden, ibvs, ladrc  # noqa: E402  (the laws use Controller above)

_LAWS: tuple[Controller, ...] = (adrc.LAW, ibvs.LAW, broyden.LAW, ladrc.LAW)
CONTROLLERS: dict[str, Controller] = {law.kind: law for law in _LAWS}
assert [law.law_id for law in _LAWS] == list(range(len(_LAWS))), "law ids are the registry order"


def controller_for(kind: str) -> Controller:
    """The law a controller.kind names."""
    return CONTROLLERS[kind]
