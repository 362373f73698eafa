"""What each float of a law's packed parameters is: the names a C template gives them."""

from __future__ import annotations

from dataclasses import dataclass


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
