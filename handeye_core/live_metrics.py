"""Run metrics kept up to date one trace row at a time, in constant memory.

The definitions are those of :mod:`handeye_core.metrics` (which computes them from a whole recorded
trace); this module folds the same sums incrementally so a dashboard can show them live over hours
without keeping the trace. Catch-up time, once reached, is remembered for the rest of the run.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from handeye_core.params import MetricsParams
from handeye_core.trace import INDEX

_T, _PX, _PY = INDEX["t"], INDEX["p_x"], INDEX["p_y"]
_RX, _RY, _UX, _UY = INDEX["p_ref_x"], INDEX["p_ref_y"], INDEX["u_x"], INDEX["u_y"]

Pair = tuple[float | None, float | None]


@dataclass(frozen=True)
class LiveSummary:
    """What a live run achieved so far; None when not yet defined (never NaN)."""

    t_s: float
    steps: int
    catch_up_s: float | None
    steady_rms_px: Pair
    steady_max_px: Pair
    final_error_px: float | None
    effort_rms_mm_s: Pair
    effort_max_mm_s: Pair
    chatter_mm_s2: Pair


class LiveMetrics:
    """Accumulates the metrics of :mod:`handeye_core.metrics` row by row (O(1) memory)."""

    def __init__(self, params: MetricsParams):
        self.params = params
        self.clear()

    def clear(self) -> None:
        """Forget everything (a new run)."""
        self.n = 0
        self.t0 = self.t_last = 0.0
        self.catch_up_s: float | None = None
        self.n_steady = 0
        self.sq_steady = [0.0, 0.0]
        self.max_steady = [0.0, 0.0]
        self.sq_u = [0.0, 0.0]
        self.max_u = [0.0, 0.0]
        self.tv_u = [0.0, 0.0]  # total variation sum |u[k] - u[k-1]|
        self.last_u: tuple[float, float] | None = None
        self.last_e = (math.nan, math.nan)

    def set_params(self, params: MetricsParams) -> None:
        """Use new catch / settle thresholds from now on (the sums so far are kept)."""
        self.params = params

    def add(self, row: tuple[float, ...]) -> None:
        """Fold one trace row (columns of handeye_core.trace.COLUMNS) into the sums."""
        t = row[_T]
        ex, ey = row[_PX] - row[_RX], row[_PY] - row[_RY]
        ux, uy = row[_UX], row[_UY]
        if self.n == 0:
            self.t0 = t
        self.n += 1
        self.t_last = t
        self.last_e = (ex, ey)
        catch = self.params.catch_px
        if self.catch_up_s is None and abs(ex) < catch and abs(ey) < catch:
            self.catch_up_s = t
        if t >= self.params.settle_s:
            self.n_steady += 1
            self.sq_steady[0] += ex * ex
            self.sq_steady[1] += ey * ey
            self.max_steady[0] = max(self.max_steady[0], abs(ex))
            self.max_steady[1] = max(self.max_steady[1], abs(ey))
        self.sq_u[0] += ux * ux
        self.sq_u[1] += uy * uy
        self.max_u[0] = max(self.max_u[0], abs(ux))
        self.max_u[1] = max(self.max_u[1], abs(uy))
        if self.last_u is not None:
            self.tv_u[0] += abs(ux - self.last_u[0])
            self.tv_u[1] += abs(uy - self.last_u[1])
        self.last_u = (ux, uy)

    def summary(self) -> LiveSummary:
        """The metrics so far."""
        n, ns = self.n, self.n_steady

        def fin(x: float) -> float | None:
            return x if math.isfinite(x) else None

        if n == 0:
            none = (None, None)
            return LiveSummary(0.0, 0, None, none, none, None, none, none, none)
        span = self.t_last - self.t0
        steady_rms: Pair = (None, None)
        steady_max: Pair = (None, None)
        if ns:
            steady_rms = (fin(math.sqrt(self.sq_steady[0] / ns)), fin(math.sqrt(self.sq_steady[1] / ns)))
            steady_max = (fin(self.max_steady[0]), fin(self.max_steady[1]))
        chatter: Pair = (None, None)
        if span > 0:
            chatter = (fin(self.tv_u[0] / span), fin(self.tv_u[1] / span))
        return LiveSummary(
            t_s=self.t_last, steps=n, catch_up_s=self.catch_up_s,
            steady_rms_px=steady_rms, steady_max_px=steady_max,
            final_error_px=fin(math.hypot(*self.last_e)),
            effort_rms_mm_s=(fin(math.sqrt(self.sq_u[0] / n)), fin(math.sqrt(self.sq_u[1] / n))),
            effort_max_mm_s=(fin(self.max_u[0]), fin(self.max_u[1])),
            chatter_mm_s2=chatter,
        )
