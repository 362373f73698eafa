"""What a live run achieved so far: the dashboard's view of the kernel's online metrics.

The sums are folded frame by frame inside the compiled kernel (kernel._metrics_add, with the
definitions of :mod:`handeye_core.metrics`, which computes them from a whole trace and stays the
test oracle); members.Members.summary reads them into a :class:`LiveSummary`. Constant memory:
a dashboard can show them live over hours without keeping the trace.
"""

from __future__ import annotations

from dataclasses import dataclass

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
    command_peak_mm_s: float | None = None  # peak |u| the law commanded, before the limits
    clipped_frames: int = 0  # frames whose command the loop's limits cut
