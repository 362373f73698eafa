"""Auto-tuning: differential evolution (scipy) over the batch engine, within a time budget.

The cost of one run, in px, from its metrics (metrics.py; lower is better, as for each metric:
metrics.LOWER_IS_BETTER):

    cost = mean(steady_rms_px over x, y)
         + w_catch   * catch_up_s
         + w_late    * max(0, catch_up_s - max_catch_up_s)      (only when max_catch_up_s is set)
         + w_effort  * mean(effort_rms_mm_s over x, y)
         + w_chatter * mean(chatter_mm_s2 over x, y)

A run that diverges, never catches the target or has no steady window costs ``w_fail``. The cost
of a parameter set is the mean over the tuning seeds. ``tune`` sets max_catch_up_s to the base
preset's catch-up on the tuning seeds unless told otherwise, so a tuned preset does not catch up
later than its base.

The search space: each tuned key (``controller.x.k0``; ``controller.*.k0`` ties x and y) between
the ``ui`` range of its field in params.py, in log10 for the fields marked ``log``. The base
preset's values are in the initial population, so the result is never worse than the base on the
tuning cost. Each generation's population (times the seeds) is one call of the batch engine.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from typing import Any
from dataclasses import dataclass, field

import numpy as np
from pydantic import BaseModel

from .errors import PresetError
from .execution import Executor, ExecutorLost, Member, Runs, run_all
from .expect import derived_description, with_description
from .laws import AXIS_GAIN_KINDS, axis_gains_refusal, facts
from .metrics import Metrics, steady_window_problem
from .params import GAIN_NAMES, Preset, TuneProvenance, field_info
from .presets import get_key, preset_from_dict, to_dict
from .sweep import expand_key, expand_values

#: Keys tuned when none are given: the 13 ADRC gains, the same on both axes ("Same ADRCs with same
#: control parameters are used in both the x and y directions").
DEFAULT_GAINS: tuple[str, ...] = tuple(f"controller.*.{name}" for name in GAIN_NAMES)

#: AXIS_GAIN_KINDS (from laws.py): the controller kinds whose parameters those gains are.


DEFAULT_SEEDS = 3  # noise seeds a tune averages over unless told otherwise


#: Runs of one generation (population x seeds) above which a tune is refused unless asked: the
#: first generation runs whole before the search can look at its budget between generations.
MAX_GENERATION_RUNS = 100_000


def generation_runs(n_keys: int, popsize: int, n_seeds: int) -> int:
    """Runs of one generation: scipy's population (popsize x keys, at least 5) x the seeds."""
    return max(5, popsize * max(1, n_keys)) * n_seeds


def check_tune_size(n_keys: int, popsize: int, n_seeds: int,
                    max_runs: float = MAX_GENERATION_RUNS) -> None:
    """Refuse a tune whose generation is too large (PresetError: its size and the flags),
    counted before any population or seed list is built."""
    runs = generation_runs(n_keys, popsize, n_seeds)
    if runs > max_runs:
        raise PresetError([f"tune: {runs:.3g} runs per generation (population {popsize} x "
                           f"{n_keys} keys x {n_seeds} seeds) exceed the limit of {max_runs:.3g};"
                           f" lower --popsize or --seeds, or raise it with --max-generation-runs {runs}"])


def tuning_seeds(base: Preset, k: int) -> list[int]:
    """The K noise seeds a tune averages over: the preset's seed + 1 .. + K (the preset's own seed
    stays unseen, for checking the result)."""
    return [base.noise.seed + j for j in range(1, k + 1)]


@dataclass(frozen=True)
class CostWeights:
    """Weights of the tuning cost (see the module docstring); units make every term px."""

    catch: float = 0.05  # px per s of catch-up
    late: float = 5.0  # px per s of catch-up beyond max_catch_up_s
    effort: float = 0.0  # px per mm/s of RMS command
    chatter: float = 1e-3  # px per mm/s² of chatter
    fail: float = 1e3  # px for a diverged run or one that never catches the target
    max_catch_up_s: float | None = None
    max_effort_mm_s: float | None = None  # a run whose peak command exceeds this costs fail

    def describe(self) -> str:
        """One line for a tuned preset's provenance."""
        late = "" if self.max_catch_up_s is None else \
            f" + {self.late:g} max(0, catch_up_s - {self.max_catch_up_s:.4g})"
        peak = "" if self.max_effort_mm_s is None else \
            f"; a peak command over {self.max_effort_mm_s:g} mm/s (the speed limit) fails"
        return (f"mean steady_rms_px + {self.catch:g} catch_up_s{late} + {self.effort:g} "
                f"effort_rms_mm_s + {self.chatter:g} chatter_mm_s2; failed run {self.fail:g}"
                f"{peak}; mean over seeds")


def check_tune(base: Preset, duration_s: float | None, source: str = "",
               length_label: str = "--duration") -> None:
    """Refuse a tune that cannot work (PresetError, one line per problem): a law that is not
    tunable (the registry's fact) or runs that end before metrics.settle_s (every run's cost needs
    its steady RMS, so every run would cost as failed). The command line and the dashboard both
    call this; ``length_label`` names their run-length field, ``source`` the preset."""
    problems = []
    kind = base.controller.kind
    if not facts(kind).tunable:
        problems.append(axis_gains_refusal(kind, "tune", source))
    length = base.scenario.duration_s if duration_s is None else duration_s
    problems.append(steady_window_problem(
        length, base.metrics.settle_s, length_label,
        "every tuning run would cost as failed (the cost needs its steady RMS)", source))
    if any(problems):
        raise PresetError([p for p in problems if p])


def run_cost(m: Metrics, w: CostWeights) -> float:
    """The cost of one run (px)."""
    return summary_cost(m, w, diverged=m.diverged)


def summary_cost(m, w: CostWeights, diverged: bool = False) -> float:
    """The cost (px) of any run summary with catch_up_s, steady_rms_px, effort_rms_mm_s and
    chatter_mm_s2 (a Metrics, or the dashboard's LiveSummary of a run so far)."""
    if (diverged or m.catch_up_s is None or None in m.steady_rms_px
            or None in m.effort_rms_mm_s or None in m.chatter_mm_s2):
        return w.fail
    c = (sum(m.steady_rms_px) / 2 + w.catch * m.catch_up_s + w.effort * sum(m.effort_rms_mm_s) / 2
         + w.chatter * sum(m.chatter_mm_s2) / 2)
    if w.max_catch_up_s is not None:
        c += w.late * max(0.0, m.catch_up_s - w.max_catch_up_s)
    if w.max_effort_mm_s is not None and (None in m.effort_max_mm_s
                                          or max(m.effort_max_mm_s) > w.max_effort_mm_s):
        return w.fail
    return min(c, w.fail) if math.isfinite(c) else w.fail


@dataclass(frozen=True)
class Dim:
    """One search dimension: a dotted key (maybe tied over both axes) and its box."""

    key: str
    lo: float
    hi: float
    log: bool

    def to_value(self, x: float) -> float:
        return float(10.0**x) if self.log else float(x)

    def to_x(self, value: float) -> float:
        return math.log10(value) if self.log else value


def _field(key: str) -> tuple[type[BaseModel], str]:
    """The model and field name of a dotted key (only model fields, no list indices)."""
    model: type[BaseModel] = Preset
    parts = key.split(".")
    for part in parts[:-1]:
        info = model.model_fields.get(part)
        ann = getattr(info, "annotation", None) if info else None
        if not (isinstance(ann, type) and issubclass(ann, BaseModel)):
            raise PresetError([f"{key}: not a tunable key (unknown table {part!r})"])
        model = ann
    if parts[-1] not in model.model_fields:
        raise PresetError([f"{key}: unknown key"])
    return model, parts[-1]


def dims_for(keys: Sequence[str]) -> list[Dim]:
    """Search dimensions from the fields' ui ranges (log10 space for log fields)."""
    dims = []
    for key in keys:
        model, name = _field(expand_key(key)[0])
        info = field_info(model, name)
        ui = info.get("ui")
        if not ui or not isinstance(info.get("default"), float):
            raise PresetError([f"{key}: not a tunable number (it has no ui range)"])
        lo, hi, log = float(ui["min"]), float(ui["max"]), bool(ui["log"])
        if log:
            lo, hi = math.log10(lo), math.log10(hi)
        dims.append(Dim(key, lo, hi, log))
    return dims


@dataclass
class TuneProgress:
    """What the search has done so far (passed to the progress callback)."""

    fraction: float  # of the time budget used
    elapsed_s: float
    generation: int
    evaluations: int
    best_cost: float
    base_cost: float


@dataclass
class TuneResult:
    """The tuned preset (with its provenance in meta.tuned) and the search's record."""

    preset: Preset
    cost_before: float
    cost_after: float
    values: dict[str, float]
    evaluations: int
    generations: int
    elapsed_s: float
    stopped: bool
    history: list[tuple[float, float]] = field(default_factory=list)  # (elapsed s, best cost)
    lost: str | None = None  # the executor was lost mid-search (its one line); best so far kept


class _Stop(Exception):
    pass


def tuning_data(base: Preset, duration_s: float | None) -> dict:
    """The base preset's raw data with the tuning runs' duration (None: the preset's own)."""
    data = to_dict(base)
    if duration_s is not None:
        data["scenario"]["duration_s"] = duration_s
    return data


def member_preset(data: dict, values: dict[str, float], seed: int) -> Preset:
    """One tuning run: the base data with the values set and the noise seed."""
    return preset_from_dict(data, "tune", {**expand_values(values), "noise.seed": seed})


class Evaluator:
    """Costs of parameter vectors: one batch of (vectors x seeds) runs per call."""

    def __init__(self, data: dict, dims: Sequence[Dim], seeds: Sequence[int],
                 weights: CostWeights, executor: Executor | None = None,
                 chunk: int | None = None):
        self.dims, self.seeds, self.weights = list(dims), list(seeds), weights
        self.data = data  # the base preset's raw data, with the tuning duration
        self.executor, self.chunk = executor, chunk
        self.evaluations = 0

    def presets(self, values: dict[str, float], seed: int) -> Preset:
        return member_preset(self.data, values, seed)

    def values(self, x: Sequence[float]) -> dict[str, float]:
        return {d.key: d.to_value(v) for d, v in zip(self.dims, x)}

    def costs(self, xs: np.ndarray, progress: Callable[[float], object] | None = None) -> np.ndarray:
        """Mean cost over the seeds of each row of xs (S, D): the population x seeds runs, in
        chunks, in this process or spread over the executor's workers."""
        n_seeds = len(self.seeds)
        total = len(xs) * n_seeds
        # Built lazily, chunk by chunk: a stop (the budget) ends a big population's batch
        # without ever describing the members it did not reach.
        members = (Member(self.data, {**expand_values(self.values(x)), "noise.seed": s}, "tune")
                   for x in xs for s in self.seeds)
        runs = Runs(members, self.executor, total, progress, self.chunk)
        done = list(runs)
        if runs.lost is not None:
            raise ExecutorLost(runs.lost)
        if runs.stopped or len(done) < total or \
                any(d.metrics is not None and d.metrics.status == "running" for d in done):
            raise _Stop
        per: dict[int, list[float]] = {}
        invalid: set[int] = set()
        for d in done:
            j = d.index // n_seeds
            if d.metrics is None:  # e.g. j_hat = 0: an invalid point costs as a failed run
                invalid.add(j)
            else:
                per.setdefault(j, []).append(run_cost(d.metrics, self.weights))
        costs = np.full(len(xs), self.weights.fail)
        for j, cs in per.items():
            if j not in invalid:
                costs[j] = float(np.mean(cs))
        self.evaluations += len(xs)
        return costs


def tune(base: Preset, keys: Sequence[str] = DEFAULT_GAINS, seeds: Sequence[int] | None = None,
         budget_s: float = 60.0, duration_s: float | None = 30.0,
         weights: CostWeights | None = None, popsize: int = 4, rng_seed: int = 0,
         base_name: str = "", progress: Callable[[TuneProgress], object] | None = None,
         executor: Executor | None = None, max_generations: int | None = None,
         chunk: int | None = None) -> TuneResult:
    """Search the keys for the lowest mean cost over the seeds, within budget_s of wall time.

    ``progress(TuneProgress)`` is called often; when it returns True the search stops and the
    best found so far is returned. duration_s shortens each tuning run (None: the preset's own);
    it must leave a steady window after metrics.settle_s. seeds default to tuning_seeds(base, DEFAULT_SEEDS).
    ``executor`` spreads each generation's population x seeds over a cluster's workers (the same
    costs, so the same search, as in this process); ``max_generations`` ends the search after that
    many generations (a search that does not depend on the machine's speed, unlike the budget).
    """
    start = time.perf_counter()
    seeds = list(seeds) if seeds is not None else tuning_seeds(base, DEFAULT_SEEDS)
    dims = dims_for(keys)
    data = tuning_data(base, duration_s)
    weights = weights or CostWeights()
    limit_mm_s = base.robot.speed_limit_mm_s
    if weights.max_effort_mm_s is None and limit_mm_s > 0.0:
        # The preset's speed limit: a tuned command never asks for more than the hand may do.
        weights = CostWeights(**{**weights.__dict__, "max_effort_mm_s": limit_mm_s})
    x0 = np.array([min(max(d.to_x(float(get_key(base, expand_key(d.key)[0]))), d.lo), d.hi) for d in dims])
    if weights.max_catch_up_s is None:
        # The base's own catch-up (worst over the seeds) becomes the limit: "no worse".
        base_values = {d.key: d.to_value(v) for d, v in zip(dims, x0)}
        done, first = run_all([Member(data, {**expand_values(base_values), "noise.seed": s},
                                      "tune") for s in seeds], executor, len(seeds), chunk=chunk)
        if first.lost is not None:
            raise ExecutorLost(first.lost)
        ms = [d.metrics for d in done if d.metrics is not None]
        if len(ms) < len(seeds):
            raise PresetError([next(d.problem for d in done if d.metrics is None)])
        catches = [m.catch_up_s for m in ms if m.catch_up_s is not None]
        limit = max(catches) if len(catches) == len(ms) else None
        weights = CostWeights(**{**weights.__dict__, "max_catch_up_s": limit})
    ev = Evaluator(data, dims, seeds, weights, executor, chunk)
    base_cost = float(ev.costs(x0[None, :])[0])
    best = {"x": x0.copy(), "cost": base_cost}
    history = [(time.perf_counter() - start, base_cost)]
    state: dict[str, Any] = {"generation": 0, "stopped": False, "lost": None}

    def report(frac_in_batch: float = 0.0) -> bool:
        elapsed = time.perf_counter() - start
        info = TuneProgress(min(1.0, elapsed / budget_s), elapsed, state["generation"],
                            ev.evaluations, best["cost"], base_cost)
        asked = bool(progress(info)) if progress is not None else False
        if asked:
            state["stopped"] = True
        return asked or elapsed >= budget_s

    def objective(xt: np.ndarray) -> np.ndarray:
        xs = np.atleast_2d(xt.T) if xt.ndim == 2 else xt[None, :]
        costs = ev.costs(xs, progress=lambda f: report(f))
        j = int(np.argmin(costs))
        if costs[j] < best["cost"]:
            best["x"], best["cost"] = xs[j].copy(), float(costs[j])
            history.append((time.perf_counter() - start, best["cost"]))
        return costs

    def callback(*_args, **_kwargs) -> bool:
        state["generation"] += 1
        if max_generations is not None and state["generation"] >= max_generations:
            return True
        return report()

    if not report():
        # imported here: scipy.optimize costs 0.1-0.2 s, paid by every command that imports this
        # module for its defaults (the CLI's tune arguments, the dashboard's panels)
        from scipy.optimize import differential_evolution

        try:
            differential_evolution(
                objective, bounds=[(d.lo, d.hi) for d in dims], x0=x0, popsize=popsize,
                init="sobol" if len(dims) > 1 else "latinhypercube", maxiter=100000, tol=0.0,
                mutation=(0.5, 1.0), recombination=0.9, seed=rng_seed, polish=False,
                vectorized=True, updating="deferred", callback=callback)
        except _Stop:
            pass
        except ExecutorLost as exc:  # the best so far is kept, as after a stop
            state["lost"], state["stopped"] = str(exc), True
    elapsed = time.perf_counter() - start
    values = ev.values(best["x"])
    provenance = TuneProvenance(
        base=base_name, gains=tuple(keys), seeds=tuple(int(s) for s in seeds),
        duration_s=float(duration_s if duration_s is not None else base.scenario.duration_s),
        budget_s=float(budget_s), elapsed_s=round(elapsed, 3), evaluations=ev.evaluations,
        cost_before=base_cost, cost_after=best["cost"], cost=weights.describe(),
        stopped=state["stopped"])
    data = to_dict(base)
    over = expand_values(values)
    over["meta.tuned"] = provenance.model_dump(mode="json")
    over["noise.seed"] = base.noise.seed
    tuned = preset_from_dict(data, "tune", over)
    # Its own description (not the base's claim): what changed, and the tune's figures.
    desc = (f"{derived_description(base, base_name or 'a preset', tuned)}; tuned: cost "
            f"{base_cost:.4g} -> {best['cost']:.4g} on seeds {list(seeds)}")
    tuned = with_description(tuned, desc)
    return TuneResult(tuned, base_cost, best["cost"], values, ev.evaluations,
                      state["generation"], elapsed, state["stopped"], history, state["lost"])


__all__ = ["AXIS_GAIN_KINDS", "MAX_GENERATION_RUNS", "check_tune", "check_tune_size",
           "generation_runs", "CostWeights", "DEFAULT_GAINS", "DEFAULT_SEEDS", "Dim",
           "TuneProgress", "TuneResult", "dims_for",
           "run_cost", "tune", "tuning_seeds"]
