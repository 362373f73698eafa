"""A tuning run of the dashboard as data, its cost estimate, and the function the child runs.

No viser here: :func:`tune_worker` runs in a spawned child process (app.runtime.processes), which
imports this module to unpickle its arguments.
"""

from __future__ import annotations

import inspect
import time
from collections.abc import Callable
from dataclasses import dataclass

from handeye_core.batch import run_batch
from handeye_core.params import Preset
from handeye_core.sweep import with_values
from handeye_core.tune import HardLimits, TuneProgress, TuneResult, dims_for, tune

_DEFAULTS = {k: v.default for k, v in inspect.signature(tune).parameters.items()}
@dataclass(frozen=True)
class TuneRequest:
    """A validated tuning run."""

    base: Preset
    base_name: str
    keys: tuple[str, ...]
    seeds: tuple[int, ...]
    budget_s: float
    duration_s: float
    limits: HardLimits | None = None  # the hard limits (None: the preset's, as tune's default)


_PROBE_S = 0.5  # simulated seconds of the batches timed to estimate one generation


def generation_sets(keys: tuple[str, ...]) -> int:
    """Parameter sets in the first generation (scipy's population: popsize x dimensions)."""
    return max(5, int(_DEFAULTS["popsize"]) * len(dims_for(keys)))


def estimate_first_generation_s(req: TuneRequest) -> float:
    """Seconds to evaluate the base and the first generation, from batches of the same sizes
    timed now over ``_PROBE_S`` simulated seconds (the run time grows with the steps)."""
    probe = with_values(req.base, {"scenario.duration_s": _PROBE_S})
    scale = req.duration_s / probe.scenario.duration_s
    members = [with_values(probe, {"noise.seed": s}) for s in req.seeds]
    t0 = time.perf_counter()
    run_batch(members)  # the base's cost (done twice: its catch-up limit, then its cost)
    base_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    run_batch(members * generation_sets(req.keys))
    population_s = time.perf_counter() - t0
    return scale * (2.0 * base_s + population_s)


def warm_up(base: Preset) -> None:
    """Load the compiled kernel (numba's cache) with one short run of ``base``'s kind."""
    run_batch([with_values(base, {"scenario.duration_s": _PROBE_S})])


def tune_worker(req: TuneRequest, *, report: Callable[[TuneProgress], None],
                should_stop: Callable[[], bool]) -> TuneResult:
    """The search, in the child process, for ``req.budget_s`` from the moment the child is ready.

    The child's start-up (spawn, imports, the kernel loaded from numba's cache: :func:`warm_up`)
    took 1 to 8 s on a loaded 2-core machine; counted against a 15 s budget it left the search
    too little to finish a generation, so the budget is the search's own.
    """
    def progress(p: TuneProgress) -> bool:
        report(p)
        return should_stop()

    warm_up(req.base)
    if should_stop():  # stopped during the start-up: search nothing, report the base
        return tune(req.base, req.keys, list(req.seeds), budget_s=req.budget_s,
                    duration_s=req.duration_s, base_name=req.base_name, progress=lambda _p: True,
                    limits=req.limits)
    return tune(req.base, req.keys, list(req.seeds), budget_s=req.budget_s,
                duration_s=req.duration_s, base_name=req.base_name, progress=progress,
                limits=req.limits)
