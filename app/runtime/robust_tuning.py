"""A tune over camera poses from the dashboard, as data, and the function its child process runs.

No viser here: :func:`robust_tune_worker` runs in a spawned child (app.runtime.processes), like
the nominal tune's :func:`app.runtime.tuning.tune_worker`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from handeye_core.robust import Aggregate, RobustResult, pose_grid, robust_tune
from handeye_core.tune import TuneProgress

from app.runtime.tuning import TuneRequest, warm_up


@dataclass(frozen=True)
class RobustTuneRequest:
    """A validated tune over poses: the nominal tune's request plus the grid and aggregate."""

    tune: TuneRequest
    yaw: str
    pitch: str
    aggregate: Aggregate

    # The nominal request's fields the Tune folder's progress and result lines read.
    budget_s = property(lambda self: self.tune.budget_s)
    keys = property(lambda self: self.tune.keys)
    seeds = property(lambda self: self.tune.seeds)
    duration_s = property(lambda self: self.tune.duration_s)


def grid_of(req: RobustTuneRequest):
    """The checked pose grid of the request (PresetError if bad)."""
    t = req.tune
    return pose_grid(t.base, req.yaw, req.pitch, None, len(t.seeds), t.duration_s)


def robust_tune_worker(req: RobustTuneRequest, *, report: Callable[[TuneProgress], None],
                       should_stop: Callable[[], bool]) -> RobustResult:
    """The search, in the child, for the budget from the moment the child is ready."""
    def progress(p: TuneProgress) -> bool:
        report(p)
        return should_stop()

    warm_up(req.tune.base)
    t = req.tune
    return robust_tune(t.base, grid_of(req), t.keys, list(t.seeds), req.aggregate,
                       budget_s=t.budget_s, base_name=t.base_name, progress=progress,
                       limits=t.limits)
