"""Robust tuning: gains that hold over a grid of camera poses, not just the nominal one.

The poses, their overrides and the out-of-view rule are the robustness study's
(handeye_core/poses.py and study.py: :class:`~handeye_core.study.StudySpec`,
``camera_overrides``, ``study_base``): a robust tune is a study of one preset whose gains are
searched. Out-of-view poses are left out and counted, as in the study.

Cost of a parameter set, px:

- per run: the tune's cost (:func:`handeye_core.tune.run_cost`: steady RMS + catch-up and chatter
  weights), or, for a run that did not catch, :func:`penalty`: a large finite value that still
  orders the failures (never caught, by its error; diverged, by how early), so the search can
  move out of a region where some pose fails;
- per pose: the mean over the seeds;
- over the in-view poses: the :class:`Aggregate`: ``worst`` (default), ``cvar:BETA`` (the mean of
  the worst 1 - BETA of the poses, at least one) or ``mean``.

The search runs one generation at a time (handeye_core/optimisers.py) on either the full grid or
an *active set*: the nominal pose plus the worst poses found so far. With an active set the
current best is checked on the whole grid every ``check_every`` generations and the worst pose
not yet active joins (MATLAB's robust tuning does the same); the population's costs are then
re-evaluated on the grown set. Either way the cost reported (and the gains returned) is the
full-grid cost of gains that were checked on the full grid.

Hard limits (:class:`handeye_core.tune.HardLimits`: the peak command, the field of view) hold on
every run of the grid: a set with a run out of them is infeasible (each pose costs
INFEASIBLE_PX + its violation), and a tune whose best checked set is infeasible is refused.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from .expect import derived_description, with_description
from .execution import Executor, ExecutorLost, Member, Runs
from .limits import run_steps, weighted_steps
from .metrics import Metrics
from .optimisers import OPTIMISERS, make_optimiser
from .params import Preset, RobustProvenance, TuneProvenance
from .errors import Problem
from .presets import PresetError, get_key, preset_from_dict, to_dict
from .poses import Pose, camera_overrides, grid_problem, is_nominal, parse_range
from .study import (DEFAULT_DURATION_S, DEFAULT_PITCH, DEFAULT_YAW, StudyPreset, StudyResult,
                    StudyRow, StudySpec, study_base)
from .sweep import expand_key, expand_values
from .tune import (DEFAULT_SEEDS, default_keys, INFEASIBLE_PX, CostWeights, Dim, HardLimits,
                   TuneInfeasible, TuneProgress, TuneResult, bounds_hint, cost_text, dims_for,
                   hard_limits, infeasible_cost, infeasible_line, is_feasible, limits_record,
                   on_bounds, progress_fraction, run_cost, tuning_seeds)
from .status import RunStatus

#: Runs (in-view poses x seeds) of one parameter set above which a robust tune is refused unless
#: asked (--max-runs): a 41 x 41 grid with 3 seeds is 5043.
MAX_SET_RUNS = 5000
#: Generations between two full-grid checks of the active set's best.
CHECK_EVERY = 5
#: Poses the active set starts with besides the nominal one (the base's worst).
ACTIVE_START = 2
MODES: tuple[str, ...] = ("active", "full")
DEFAULT_MODE = "active"
#: CMA-ES reached a lower worst-pose cost than DE in the same 20 000 runs (docs/robust-tuning.md).
DEFAULT_OPTIMISER = "cmaes"


@dataclass(frozen=True)
class Aggregate:
    """How the per-pose costs of one parameter set become one number."""

    kind: str  # "worst", "cvar" or "mean"
    beta: float = 0.0

    def __call__(self, costs: np.ndarray) -> np.ndarray:
        """Aggregate over the last axis of costs (..., P)."""
        c = np.asarray(costs, dtype=float)
        if self.kind == "worst":
            return c.max(axis=-1)
        if self.kind == "mean":
            return c.mean(axis=-1)
        k = cvar_count(c.shape[-1], self.beta)
        return np.sort(c, axis=-1)[..., -k:].mean(axis=-1)

    def __str__(self) -> str:
        return f"cvar:{self.beta:g}" if self.kind == "cvar" else self.kind


def cvar_count(poses: int, beta: float) -> int:
    """How many of the worst poses ``cvar:beta`` averages: ceil((1 - beta) P), at least 1."""
    return max(1, math.ceil((1.0 - beta) * poses - 1e-9))


AGGREGATE_FLAG = "--aggregate"  # the command-line flag of the aggregate


def parse_aggregate(text: str) -> Aggregate:
    """``worst``, ``mean`` or ``cvar:BETA`` with 0 < BETA < 1 (PresetError: the Problem of the
    field "aggregate")."""
    t = text.strip().lower()
    if t in ("worst", "mean"):
        return Aggregate(t)
    if t.startswith("cvar:"):
        try:
            beta = float(t[5:])
        except ValueError:
            beta = math.nan
        if not 0.0 < beta < 1.0:  # NaN fails too
            raise PresetError([Problem("aggregate", text, "BETA must be a number in (0, 1), e.g. "
                                       "cvar:0.8 (the mean of the worst 20 % of the poses)",
                                       AGGREGATE_FLAG)])
        return Aggregate("cvar", beta)
    raise PresetError([Problem("aggregate", text, "unknown aggregate; use worst, mean or "
                               "cvar:BETA", AGGREGATE_FLAG)])


def penalty(m: Metrics | None, w: CostWeights) -> float:
    """The finite cost of a run that did not catch, ordered: never caught (fail + its error, up to
    2 fail) < diverged (2 fail to 3 fail, earlier is worse) < invalid (4 fail)."""
    if m is None:
        return 4.0 * w.fail
    if m.diverged:
        at = m.diverged_at_s if m.diverged_at_s is not None else 0.0
        return 3.0 * w.fail - w.fail * min(1.0, max(0.0, at / max(m.duration_s, 1e-9)))
    err = [v for v in m.steady_rms_px if v is not None]
    e = sum(err) / len(err) if err else (m.final_error_px if m.final_error_px is not None
                                         else w.fail)
    e = e if math.isfinite(e) else w.fail
    return w.fail + min(max(e, 0.0), w.fail * (1 - 1e-9))


def pose_run_cost(m: Metrics | None, w: CostWeights) -> float:
    """One run's cost in a robust tune: the tune's cost when it caught, else :func:`penalty`."""
    if m is None or m.diverged or m.catch_up_s is None or None in m.steady_rms_px:
        return penalty(m, w)
    return run_cost(m, w)


@dataclass
class PoseGrid:
    """The grid of a robust tune: the study's spec of the base preset, with its in-view poses."""

    spec: StudySpec
    base: Preset
    poses: list[Pose]  # in view, grid order
    out_of_view: int

    @property
    def nominal(self) -> int | None:
        """Index in ``poses`` of the nominal pose (None when it is not on the grid)."""
        return next((i for i, p in enumerate(self.poses) if is_nominal(self.base, p)), None)

    def steps(self) -> int:
        """Integration steps of one parameter set over the grid (its in-view poses x seeds), with
        image-mode frames weighted (limits.weighted_steps): the size of a live map's job."""
        length = self.spec.duration_s if self.spec.duration_s is not None else \
            self.base.scenario.duration_s
        return weighted_steps(self.base, len(self.poses) * self.spec.seeds *
                              run_steps(length, self.base.sim.dt_s))

    def describe(self) -> str:
        s = self.spec
        dist = "nominal distance" if s.distances is None else \
            f"distance {s.distances[0]:g}..{s.distances[-1]:g} mm ({len(s.distances)})"
        return (f"yaw {s.yaw[0]:g}..{s.yaw[-1]:g} deg ({len(s.yaw)}) x pitch {s.pitch[0]:g}.."
                f"{s.pitch[-1]:g} deg ({len(s.pitch)}) x {dist}: {len(self.poses)} poses in view"
                + (f", {self.out_of_view} out of view (left out)" if self.out_of_view else ""))


def pose_grid(base: Preset, yaw: str = DEFAULT_YAW, pitch: str = DEFAULT_PITCH,
              distance_mm: str | None = None, seeds: int = DEFAULT_SEEDS,
              duration_s: float | None = DEFAULT_DURATION_S,
              max_runs: int = MAX_SET_RUNS) -> PoseGrid:
    """The checked grid of a robust tune (PresetError with one line per problem): ranges as
    ``A:B:N``; refused when every pose is out of view or one set is more than max_runs runs."""
    dist = parse_range("distance_mm", distance_mm).values if distance_mm else None
    spec = StudySpec([StudyPreset("tune", base)], parse_range("yaw", yaw).values,
                     parse_range("pitch", pitch).values, dist, seeds, duration_s)
    spec.check(max_runs=10**12)  # its own rules (settle window, hand in front); size below
    views = spec.views(spec.presets[0])
    poses = [p for p in spec.poses(base) if not views[p]]
    if not poses:
        why = next(iter(views.values()))
        raise PresetError([grid_problem("poses", "", f"every one of the {len(views)} poses is "
                                        f"out of view (e.g. {why}); choose a smaller grid")])
    if len(poses) * seeds > max_runs:
        raise PresetError([grid_problem(
            "poses", "", f"{len(poses)} poses x {seeds} seeds = {len(poses) * seeds} runs per "
            f"parameter set exceeds the limit of {max_runs}; shrink the grid"
            + (" or the seeds" if seeds > 1 else ""),
            allow="--max-runs")])
    return PoseGrid(spec, base, poses, len(views) - len(poses))


class TuneStopped(PresetError):
    """A robust tune stopped by its user before it had a result (before the base preset was
    evaluated): the command line exits 130, as for Ctrl-C; the dashboard says it stopped."""


class PoseEvaluator:
    """Per-pose costs of parameter vectors: one batch of (sets x poses x seeds) runs per call."""

    def __init__(self, grid: PoseGrid, dims: Sequence[Dim], seeds: Sequence[int],
                 weights: CostWeights, executor: Executor | None = None,
                 chunk: int | None = None, limits: HardLimits = HardLimits()):
        self.grid, self.dims, self.seeds, self.weights = grid, list(dims), list(seeds), weights
        self.limits = limits
        self.breaches: list[str] = []  # of the last call's rows: their worst run's breach
        self.data = study_base(grid.base, grid.spec.duration_s)
        self.overs = [camera_overrides(grid.base, p) for p in grid.poses]
        self.executor, self.chunk = executor, chunk
        self.evaluations = 0  # parameter sets evaluated (on however many poses)
        self.runs = 0

    def values(self, u: Sequence[float]) -> dict[str, float]:
        """Key values of a point of the unit box."""
        return {d.key: d.to_value(d.lo + float(v) * (d.hi - d.lo)) for d, v in zip(self.dims, u)}

    def members(self, u: Sequence[float], poses: Sequence[int]) -> list[Member]:
        gains = expand_values(self.values(u))
        return [Member(self.data, {**self.overs[p], **gains, "noise.seed": s}, "robust")
                for p in poses for s in self.seeds]

    def costs(self, us: np.ndarray, poses: Sequence[int],
              progress: Callable[[float], object] | None = None,
              keep: list | None = None) -> np.ndarray:
        """Per-pose costs (S, len(poses)) of the rows of us; raises _Stop when stopped.
        ``keep`` receives the Done records (for the study's summary of a full check).

        A row with a run out of the hard limits is infeasible: each of its poses costs
        INFEASIBLE_PX + that pose's worst violation (0 within), so any aggregate of the row is
        infeasible, ranked by how far out, and the worst pose is the one most out."""
        members = [m for u in us for m in self.members(u, poses)]
        runs = Runs(members, self.executor, len(members), progress, self.chunk)
        done = list(runs)
        if runs.lost is not None:
            raise ExecutorLost(runs.lost)
        if runs.stopped or len(done) < len(members) or \
                any(d.metrics is not None and d.metrics.status == RunStatus.RUNNING.word
                    for d in done):
            raise _Stop
        shape = (len(us), len(poses), len(self.seeds))
        per = np.array([pose_run_cost(d.metrics, self.weights) for d in done]).reshape(shape)
        viol = np.array([self.limits.violation(d.metrics) for d in done]).reshape(shape)
        self.breaches = []
        for j in range(len(us)):
            k = int(np.argmax(viol[j]))  # the worst run of row j (flat over poses x seeds)
            d = done[j * shape[1] * shape[2] + k]
            pose = self.grid.poses[poses[k // shape[2]]]
            self.breaches.append(
                f"{self.limits.breaches(d.metrics)} (pose yaw {pose.yaw_deg:g} / pitch "
                f"{pose.pitch_deg:g} deg, seed {self.seeds[k % shape[2]]})"
                if viol[j].flat[k] > 0 else "")
        self.evaluations += len(us)
        self.runs += len(members)
        if keep is not None:
            keep.extend(done)
        costs = per.mean(axis=2)
        pose_viol = viol.max(axis=2)
        out = pose_viol.max(axis=1) > 0.0
        costs[out] = infeasible_cost(pose_viol[out])
        return costs

    def study(self, done: Sequence) -> StudyResult:
        """The study of one full check (its rows, with the tuning seeds) for worst / median."""
        n = len(self.seeds)
        p = len(self.grid.poses)  # done may be one set's slice of a bigger batch
        rows = [StudyRow("tune", self.grid.base.controller.kind,
                         self.grid.poses[(d.index // n) % p], self.seeds[d.index % n], d.metrics,
                         d.problem) for d in done]
        return StudyResult(self.grid.spec, rows)


class _Stop(Exception):
    pass


@dataclass
class RobustResult(TuneResult):
    """A robust tune's result: the tuned preset (provenance in meta.tuned, with meta.tuned.robust)
    and the record; ``cost_after`` is the full-grid cost of the returned values."""

    pose_costs: list[float] = field(default_factory=list)  # of the returned values, per pose
    active: list[Pose] = field(default_factory=list)
    summary: dict = field(default_factory=dict)  # the study's summary on the grid (tuning seeds)


def robust_tune(base: Preset, grid: PoseGrid, keys: Sequence[str] | None = None,
                seeds: Sequence[int] | None = None, aggregate: Aggregate = Aggregate("worst"),
                budget_s: float = 600.0, weights: CostWeights | None = None, popsize: int = 4,
                rng_seed: int = 0, base_name: str = "",
                progress: Callable[[TuneProgress], object] | None = None,
                executor: Executor | None = None, max_generations: int | None = None,
                chunk: int | None = None, optimiser: str = DEFAULT_OPTIMISER,
                mode: str = DEFAULT_MODE, check_every: int = CHECK_EVERY,
                starts: Sequence[dict[str, float]] = (),
                run_budget: int | None = None, limits: HardLimits | None = None,
                ranges: Mapping[str, tuple[float, float]] | None = None) -> RobustResult:
    """Search ``keys`` for the lowest aggregate over the grid's poses (module docstring).

    As :func:`handeye_core.tune.tune`: ``budget_s`` of wall time, ``progress`` returning True
    stops (the best checked so far is returned), ``max_generations`` makes the search independent
    of the machine's speed, ``executor`` spreads the runs over a cluster (the same costs). The
    late-catch-up term is off unless ``weights.max_catch_up_s`` is given (the base does not catch
    everywhere, so its catch-up is no limit). ``starts``: other key values put in the first
    generation beside the base's (e.g. another preset's gains). ``run_budget``: also stop after
    that many simulated runs (a budget that does not depend on the machine's load).
    ``limits`` (default :func:`~handeye_core.tune.hard_limits` of ``base``) hold on every run of
    the grid; :class:`~handeye_core.tune.TuneInfeasible` when the best checked breaks one.
    ``ranges``: search ranges in place of the fields' ui ranges, as for the tune. ``keys``
    default to those the law names (:func:`~handeye_core.tune.default_keys`).
    """
    if optimiser not in OPTIMISERS:
        raise PresetError([Problem("optimiser", optimiser, f"one of {', '.join(OPTIMISERS)}",
                                   "--optimiser")])
    if mode not in MODES:
        raise PresetError([Problem("evaluate", mode, f"one of {', '.join(MODES)}", "--evaluate")])
    t0 = time.perf_counter()
    seeds = list(seeds) if seeds is not None else tuning_seeds(base, DEFAULT_SEEDS)
    keys = default_keys(base) if keys is None else keys
    dims = dims_for(keys, ranges)
    weights = weights or CostWeights()
    limits = hard_limits(base) if limits is None else limits
    ev = PoseEvaluator(grid, dims, seeds, weights, executor, chunk, limits)
    everyone = list(range(len(grid.poses)))

    def unit(values: dict[str, float]) -> np.ndarray:
        u = [(min(max(d.to_x(float(values[d.key])), d.lo), d.hi) - d.lo) / (d.hi - d.lo)
             for d in dims]
        return np.array(u)

    base_u = unit({d.key: get_key(base, expand_key(d.key)[0]) for d in dims})
    start_us = [base_u] + [unit({**ev.values(base_u), **s}) for s in starts]
    state = {"generation": 0, "stopped": False}
    best: dict = {}

    def report(_f: float = 0.0) -> bool:
        el = time.perf_counter() - t0
        info = TuneProgress(progress_fraction(el, budget_s, state["generation"], max_generations),
                            el, state["generation"], ev.evaluations,
                            best.get("cost", math.nan), best.get("base", math.nan))
        if progress is not None and progress(info):
            state["stopped"] = True
        return state["stopped"] or el >= budget_s or \
            (run_budget is not None and ev.runs >= run_budget)

    def take(u: np.ndarray, cost: float, per: np.ndarray, done: list, breach: str) -> None:
        """u was evaluated on the full grid: the best checked so far follows."""
        if "cost" not in best or cost < best["cost"]:
            best.update(u=u.copy(), cost=cost, per=per, done=done, breach=breach)
            history.append((time.perf_counter() - t0, cost))

    def user_stop(_f: float = 0.0) -> bool:
        report()
        return state["stopped"]

    def full_check(u: np.ndarray, poll: Callable[[float], bool] = report) -> np.ndarray:
        keep: list = []
        per = ev.costs(u[None, :], everyone, poll, keep)[0]
        take(u, float(aggregate(per)), per, keep, ev.breaches[0])
        return per

    history: list[tuple[float, float]] = []
    keep0: list = []
    try:
        first = ev.costs(np.array(start_us), everyone, report, keep0)  # every start, full grid
    except _Stop:
        if state["stopped"]:  # the user's stop (Ctrl-C, the Stop button): not bad input
            raise TuneStopped(["robust tune: stopped before the base preset was evaluated; "
                               "nothing written"]) from None
        raise PresetError([Problem("budget_s", f"{budget_s:g}", "ended before the base preset "
                                   "was evaluated on the grid: raise it", "--budget-s",
                                   source="robust tune")]) from None
    totals = aggregate(first)
    best["base"] = float(totals[0])
    order = [int(i) for i in np.argsort(totals, kind="stable")]
    size = len(everyone) * len(seeds)
    take(start_us[order[0]], float(totals[order[0]]), first[order[0]],
         keep0[order[0] * size:(order[0] + 1) * size], ev.breaches[order[0]])
    if mode == "full":
        active = everyone
    else:  # the nominal pose and the best start's worst poses
        worst = [int(i) for i in np.argsort(-first[order[0]], kind="stable") if i != grid.nominal]
        active = sorted({*([grid.nominal] if grid.nominal is not None else []),
                         *worst[:ACTIVE_START]})
    opt = make_optimiser(optimiser, [start_us[i] for i in order], popsize, rng_seed)
    cand: dict = {"u": best["u"], "cost": math.inf, "checked": True}  # best on the active set
    try:
        while not report():
            us = opt.ask()
            keep: list = []
            per = ev.costs(us, active, report, keep if mode == "full" else None)
            costs = aggregate(per)
            opt.tell(us, costs)
            j = int(np.argmin(costs))
            if mode == "full":
                take(us[j], float(costs[j]), per[j], keep[j * size:(j + 1) * size],
                     ev.breaches[j])
            elif costs[j] < cand["cost"]:
                cand = {"u": us[j].copy(), "cost": float(costs[j]), "checked": False}
            state["generation"] += 1
            if max_generations is not None and state["generation"] >= max_generations:
                break
            if mode == "active" and state["generation"] % check_every == 0:
                active = _grow(active, full_check(cand["u"]))
                cand["checked"] = True
                pop = opt.population()
                if len(pop):
                    opt.refresh(aggregate(ev.costs(pop, active, report)))
                cand["cost"] = math.inf  # the set changed: the next generation sets it again
        if mode == "active" and not cand["checked"]:
            full_check(cand["u"], user_stop)  # the last candidate on the whole grid, even past
            # the budget (one set): the result is always a full-grid value
    except _Stop:
        pass
    except ExecutorLost as exc:  # the best so far is kept, as after a stop
        state["lost"], state["stopped"] = str(exc), True
    if not is_feasible(best["cost"]):
        raise TuneInfeasible(infeasible_line(limits, ev.evaluations, best["cost"] - INFEASIBLE_PX,
                                             best["breach"]), best["cost"] - INFEASIBLE_PX)
    elapsed = time.perf_counter() - t0
    fraction = progress_fraction(elapsed, budget_s, state["generation"], max_generations)
    return _result(base, grid, ev, keys, seeds, aggregate, budget_s, weights, base_name, best,
                   history, state, elapsed, optimiser, mode, [grid.poses[i] for i in active],
                   limits, fraction)


def _grow(active: list[int], per: np.ndarray) -> list[int]:
    """The active set plus the worst pose of ``per`` (full grid) not in it yet."""
    for i in np.argsort(-per, kind="stable"):
        if int(i) not in active:
            return sorted([*active, int(i)])
    return active


def _result(base, grid, ev, keys, seeds, aggregate, budget_s, weights, base_name, best, history,
            state, elapsed, optimiser, mode, active, limits, fraction) -> RobustResult:
    values = ev.values(best["u"])
    bounds = on_bounds(values, ev.dims)
    summary = ev.study(best["done"]).maps()[0].summary() if best.get("done") else {}
    s = grid.spec
    robust = RobustProvenance(
        yaw_deg=s.yaw, pitch_deg=s.pitch,
        distance_mm=tuple(s.distances) if s.distances is not None else (),
        poses=len(grid.poses), out_of_view=grid.out_of_view, aggregate=str(aggregate),
        optimiser=optimiser, evaluate=mode, generations=state["generation"], runs=ev.runs,
        active_poses=tuple(f"{p.yaw_deg:g}/{p.pitch_deg:g}/{p.distance_mm:g}" for p in active)
        if mode == "active" else (),
        caught=int(summary.get("caught", 0)),
        worst_steady_rms_px=summary.get("worst_steady_rms_px"),
        median_steady_rms_px=summary.get("median_steady_rms_px"))
    provenance = TuneProvenance(
        base=base_name, gains=tuple(keys), seeds=tuple(int(x) for x in seeds),
        duration_s=float(s.duration_s if s.duration_s is not None else base.scenario.duration_s),
        budget_s=float(budget_s), elapsed_s=round(elapsed, 3), evaluations=ev.evaluations,
        cost_before=best["base"], cost_after=best["cost"],
        cost=f"{aggregate} over poses of ({weights.describe()}); a run that did not catch: "
             f"the ordered penalty of handeye_core.robust", stopped=state["stopped"],
        robust=robust, **limits_record(limits, ev.dims, bounds))
    over = expand_values(values)
    over["meta.tuned"] = provenance.model_dump(mode="json")
    over["noise.seed"] = base.noise.seed
    tuned = preset_from_dict(to_dict(base), "tune", over)
    # Its own description, as a plain tune's (not the base's claim): what changed, and the figures.
    tuned = with_description(tuned, (
        f"{derived_description(base, base_name or 'a preset', tuned)}; tuned over "
        f"{len(grid.poses)} camera poses: {aggregate} cost {cost_text(best['base'])} -> "
        f"{cost_text(best['cost'])} on seeds {list(seeds)}"))
    return RobustResult(tuned, best["base"], best["cost"], values, ev.evaluations,
                        state["generation"], elapsed, state["stopped"], history,
                        lost=state.get("lost"), on_bounds=bounds,
                        bounds_hint=bounds_hint(bounds, ev.dims), fraction=fraction,
                        pose_costs=[float(c) for c in best["per"]], active=active,
                        summary=summary)


__all__ = ["Aggregate", "MAX_SET_RUNS", "MODES", "PoseEvaluator", "PoseGrid", "RobustResult",
           "cvar_count", "parse_aggregate", "penalty", "pose_grid", "pose_run_cost",
           "robust_tune"]
