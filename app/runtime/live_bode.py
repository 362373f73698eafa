"""The live Bode view: the on-screen preset's measured frequency response (handeye_core.frequency),
and the pinned reference's, recomputed in the background after every change, in a worker process
of its own.

The machinery is the live robustness map's (app/runtime/robust_map.py: one long-lived spawned
child, a debounce, a newer change stopping the current sweep at its next progress poll, a result
shown only if it is of the newest request); only what the child computes differs:
:func:`compute_bode`. The child keeps the last few curves it measured, so re-pinning or an echo
of a change does not measure a preset twice.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from handeye_core.frequency import BodeRequest, Curve
from handeye_core.params import Preset

from app.runtime.robust_map import LiveMap

CACHE = 6  # curves the child keeps
ANALYTIC_POINTS = 80  # the LADRC's analytic curves, points over the measured band


@dataclass(frozen=True)
class BodeLiveRequest:
    """One view: ``preset`` (on screen) and ``pinned`` (the reference's, or None) under
    ``request``; ``analytic`` also draws the LADRC's analytic loop with both observers."""

    id: int
    preset: Preset
    pinned: Preset | None
    request: BodeRequest
    max_steps: float


@dataclass
class BodeLiveResult:
    """The curves of a view: the on-screen preset's measured one, the pinned reference's (None
    when nothing is pinned), the LADRC's analytic curves per observer (euler, zoh), or the one
    line saying why there are none (``problem``); how long it took."""

    id: int
    measured: Curve | None = None
    pinned: Curve | None = None
    analytic: dict[str, Curve] = field(default_factory=dict)
    problem: str = ""
    compute_s: float = 0.0
    cpu_s: float = 0.0
    submitted_at: float = 0.0  # time.monotonic() of its submit (in this process)
    shown_at: float = 0.0


_cache: list[tuple[tuple[Preset, BodeRequest], Curve]] = []  # the child's, newest last


def _measured(preset: Preset, req: BodeRequest, stop: Callable[[], bool]) -> Curve | None:
    from handeye_core.frequency import measure

    key = (preset, req)
    for k, curve in _cache:
        if k == key:
            return curve
    (curve,) = measure(preset, req, progress=lambda _f: stop())
    if stop():
        return None
    _cache.append((key, curve))
    del _cache[:-CACHE]
    return curve


def compute_bode(req: BodeLiveRequest,
                 stop: Callable[[], bool] = lambda: False) -> BodeLiveResult | None:
    """The curves of ``req`` (None when ``stop()`` turned True before they were measured)."""
    import numpy as np

    from handeye_core.errors import PresetError
    from handeye_core.frequency import analytic_curve, check_request
    from handeye_core.sweep import with_values

    t0, c0 = time.perf_counter(), time.process_time()
    out = BodeLiveResult(req.id)
    try:
        check_request(req.preset, req.request, "Bode", req.max_steps)
        if req.pinned is not None:
            check_request(req.pinned, req.request, "Bode (pinned)", req.max_steps)
    except PresetError as exc:
        out.problem = "; ".join(exc.problems)
        return out
    out.measured = _measured(req.preset, req.request, stop)
    if out.measured is None:
        return None
    if req.pinned is not None:
        out.pinned = _measured(req.pinned, req.request, stop)
        if out.pinned is None:
            return None
    if req.preset.controller.kind == "ladrc":
        f = req.request.freqs_hz
        fine = np.geomspace(min(f), max(f), ANALYTIC_POINTS)
        for disc in ("euler", "zoh"):
            p = with_values(req.preset, {"controller.ladrc.discretisation": disc}, "Bode")
            out.analytic[disc] = analytic_curve(p, req.request.axis, fine, req.request.input)
    out.compute_s = time.perf_counter() - t0
    out.cpu_s = time.process_time() - c0
    return out


class LiveBode(LiveMap):
    """The worker of the live Bode view: :class:`LiveMap`'s, computing :func:`compute_bode`."""

    def __init__(self, on_result: Callable[[BodeLiveResult], None],
                 on_error: Callable[[str], None], **kwargs: Any):
        super().__init__(on_result, on_error, compute=compute_bode,  # type: ignore[arg-type]
                         name="handeye-bode", what="the Bode view", **kwargs)

    def submit_bode(self, preset: Preset, pinned: Preset | None, request: BodeRequest,
                    max_steps: float) -> int:
        """Ask for the view of ``preset`` beside ``pinned`` (returns at once); the request id."""
        key = (preset, pinned, request, float(max_steps))
        return self.submit_request(key, lambda rid: BodeLiveRequest(rid, *key))


__all__ = ["BodeLiveRequest", "BodeLiveResult", "LiveBode", "compute_bode"]
