"""The live margins: the on-screen preset's margins (handeye_core/margins.py), recomputed in the
background after every change, in a worker process of its own.

The machinery is the live robustness map's (app/runtime/robust_map.py: one long-lived spawned
child, a debounce, a newer change stopping the current search at its next progress poll, a result
shown only if it is of the newest request); only what the child computes differs:
:func:`compute_margins`.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from handeye_core.margins import MarginSpec
from handeye_core.params import Preset

from app.runtime.robust_map import LiveMap


@dataclass(frozen=True)
class MarginsRequest:
    """One search: ``preset`` (its runs already of the length wanted) under ``spec``."""

    id: int
    preset: Preset
    spec: MarginSpec
    max_steps: float


@dataclass
class MarginsResult:
    """A finished search: the JSON of :class:`~handeye_core.margins.MarginResult` (``margins``),
    or the one line saying why there are none (``problem``: the preset does not hold the rule),
    and how long it took."""

    id: int
    margins: dict[str, Any] = field(default_factory=dict)
    problem: str = ""
    length_s: float = 0.0  # the length of the search's runs, s
    compute_s: float = 0.0
    cpu_s: float = 0.0  # CPU seconds of the worker for it (the wall time on an idle core)
    submitted_at: float = 0.0  # time.monotonic() of its submit (in this process)
    shown_at: float = 0.0


def compute_margins(req: MarginsRequest,
                    stop: Callable[[], bool] = lambda: False) -> MarginsResult | None:
    """The margins of ``req`` (None when ``stop()`` turned True before the search ended)."""
    from handeye_core.errors import PresetError
    from handeye_core.margins import search

    t0, c0 = time.perf_counter(), time.process_time()
    length = req.preset.scenario.duration_s
    try:
        result = search(req.preset, req.spec, "margins", req.max_steps,
                        progress=lambda _f: stop())
    except PresetError as exc:  # the preset does not hold the rule (or cannot be searched)
        return MarginsResult(req.id, problem="; ".join(exc.problems), length_s=length,
                             compute_s=time.perf_counter() - t0,
                             cpu_s=time.process_time() - c0)
    if result.stopped:
        return None
    return MarginsResult(req.id, result.to_dict(), length_s=length,
                         compute_s=time.perf_counter() - t0, cpu_s=time.process_time() - c0)


class LiveMargins(LiveMap):
    """The worker of the live margins: :class:`LiveMap`'s, computing :func:`compute_margins`."""

    def __init__(self, on_result: Callable[[MarginsResult], None],
                 on_error: Callable[[str], None], **kwargs: Any):
        super().__init__(on_result, on_error, compute=compute_margins,  # type: ignore[arg-type]
                         name="handeye-margins", what="the margins", **kwargs)

    def submit_margins(self, preset: Preset, spec: MarginSpec, max_steps: float) -> int:
        """Ask for the margins of ``preset`` (returns at once); the request id."""
        key = (preset, spec, float(max_steps))
        return self.submit_request(key, lambda rid: MarginsRequest(rid, *key))


__all__ = ["LiveMargins", "MarginsRequest", "MarginsResult", "compute_margins"]
