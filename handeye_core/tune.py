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

Hard limits (:class:`HardLimits`, as MATLAB systune's hard goals): the peak speed the law
commands (``Metrics.command_peak_mm_s``, before the loop's own limits cut it) and the hand's
image staying a margin inside the image (``Metrics.image_peak_px`` per axis). A parameter set
with a run that breaks one is *infeasible*: it costs ``INFEASIBLE_PX`` + its normalised
violation (the worst over its runs: how far out, as a fraction of the limit), so it ranks behind
every feasible set and the search moves toward feasibility. A tune whose best set is infeasible
is refused (:class:`TuneInfeasible`, naming the least violation found).

The search space: each tuned key (``controller.x.k0``; ``controller.*.k0`` ties x and y) between
the ``ui`` range of its field in params.py (or the range given for it: ``ranges``, the CLI's
``--range KEY=LO:HI``), in log10 for the fields marked ``log``. The base preset's values (clipped
into the ranges) are in the initial population, so the result is never worse than the base on
the tuning cost. Tuned keys that end within ``BOUND_TOL`` of their range's ends are named
(:func:`on_bounds`; ``meta.tuned.on_bounds``). Each generation's population (times the seeds)
is one call of the batch engine.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any
from dataclasses import dataclass, field

import numpy as np
from pydantic import BaseModel

from .errors import PresetError, Problem
from .execution import Executor, ExecutorLost, Member, Runs, run_all
from .expect import derived_description, with_description
from .laws import AXIS_GAIN_KINDS, LAWS, facts, tune_refusal
from .metrics import Metrics, steady_window_problem
from .params import Preset, TuneProvenance, field_info
from .presets import get_key, preset_from_dict, to_dict
from .sweep import expand_key, expand_values
from .status import RunStatus

#: Keys tuned on a preset of the default law (the first of laws.LAWS, the ADRC) when none are
#: given: its 13 gains, the same on both axes. Every law names its own (laws.LawFacts.tune):
#: :func:`default_keys`.
DEFAULT_GAINS: tuple[str, ...] = LAWS[0].tune


def default_keys(base: Preset) -> tuple[str, ...]:
    """The keys a tune of ``base`` varies when none are given: those its law names."""
    return facts(base.controller.kind).tune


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
        raise PresetError([Problem(
            "tune", "", f"{runs:.3g} runs per generation (population {popsize} x {n_keys} keys x "
            f"{n_seeds} seeds) exceed the limit of {max_runs:.3g}; lower the population or the "
            "seeds", allow="--max-generation-runs", need=str(runs))])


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

    def describe(self) -> str:
        """One line for a tuned preset's provenance."""
        late = "" if self.max_catch_up_s is None else \
            f" + {self.late:g} max(0, catch_up_s - {self.max_catch_up_s:.4g})"
        return (f"mean steady_rms_px + {self.catch:g} catch_up_s{late} + {self.effort:g} "
                f"effort_rms_mm_s + {self.chatter:g} chatter_mm_s2; failed run {self.fail:g}; "
                "mean over seeds")


def check_tune(base: Preset, duration_s: float | None, source: str = "") -> None:
    """Refuse a tune that cannot work (PresetError, one line per problem): a law that is not
    tunable (the registry's fact) or runs that end before metrics.settle_s (every run's cost needs
    its steady RMS, so every run would cost as failed). The command line and the dashboard both
    call this and word the run length's problem (field "duration_s") each with its own name for
    it; ``source`` names the preset."""
    problems = []
    kind = base.controller.kind
    problems.append(tune_refusal(kind, source))
    length = base.scenario.duration_s if duration_s is None else duration_s
    problems.append(steady_window_problem(
        length, base.metrics.settle_s,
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
    return min(c, w.fail) if math.isfinite(c) else w.fail


#: The cost of an infeasible parameter set, before its violation is added: more than any feasible
#: cost (a failed run costs CostWeights.fail, 1e3; the robust tune's penalties reach 4 fail).
INFEASIBLE_PX = 1e4
#: The largest violation counted (a fraction of the limit), and that of a run that diverged or
#: was invalid (its peaks are unknown): every infeasible cost is finite, and even a limit a
#: million times too tight still ranks its candidates.
VIOLATION_CAP = 1e9
#: The field-of-view rule's margin unless told otherwise: the hand's image stays this far
#: inside the image's edge.
FOV_MARGIN_PX = 10.0


@dataclass(frozen=True)
class HardLimits:
    """Hard limits of a tune: a parameter set whose run breaks one is infeasible.

    ``max_speed_mm_s``: the largest peak speed |(u_x, u_y)| the law may command
    (Metrics.command_peak_mm_s, before the loop's limits), mm/s; None: no speed limit.
    ``fov_half_px``: the largest |p| per axis (Metrics.image_peak_px), px: half the image less
    ``fov_margin_px``; None: no field-of-view rule.
    """

    max_speed_mm_s: float | None = None
    fov_margin_px: float | None = None
    fov_half_px: tuple[float, float] | None = None

    @property
    def active(self) -> bool:
        return self.max_speed_mm_s is not None or self.fov_half_px is not None

    def violation(self, m: Metrics | None) -> float:
        """How far a run is out of the limits, as a fraction of each limit (0: within), summed
        over the limits it breaks and capped at VIOLATION_CAP; a run without metrics, diverged
        or lost is at the cap (its peaks are unknown)."""
        if not self.active:
            return 0.0
        if m is None or m.diverged or m.status == RunStatus.LOST.word:
            return VIOLATION_CAP
        v = 0.0
        if self.max_speed_mm_s is not None:
            peak = m.command_peak_mm_s
            if peak is None or not math.isfinite(peak):
                return VIOLATION_CAP
            v += max(0.0, peak / self.max_speed_mm_s - 1.0)
        if self.fov_half_px is not None:
            for peak, half in zip(m.image_peak_px, self.fov_half_px):
                if peak is None or not math.isfinite(peak):
                    return VIOLATION_CAP
                v += max(0.0, (peak - half) / half)
        return min(v, VIOLATION_CAP)

    def breaches(self, m: Metrics | None) -> str:
        """What a run breaks, for people ("" when it is within every limit)."""
        if not self.active or self.violation(m) == 0.0:
            return ""
        if m is None:
            return "an invalid parameter set"
        if m.diverged or m.status == RunStatus.LOST.word:
            return f"the run {m.status} ({m.diverge_reason or m.lost_reason})"
        out = []
        peak = m.command_peak_mm_s
        if self.max_speed_mm_s is not None and (peak is None or peak > self.max_speed_mm_s):
            shown = "unknown" if peak is None else f"{peak:.3g} mm/s"
            out.append(f"peak command {shown} > the speed limit {self.max_speed_mm_s:g} mm/s")
        if self.fov_half_px is not None:
            for axis, p, half in zip("xy", m.image_peak_px, self.fov_half_px):
                if p is None or p > half:
                    shown = "unknown" if p is None else f"{p:.3g} px"
                    out.append(f"image |p_{axis}| {shown} > {half:g} px (the field-of-view "
                               f"margin, {self.fov_margin_px:g} px inside the image)")
        return "; ".join(out)

    def describe(self) -> str:
        """One line for the provenance: the limits a tuned preset met on every tuning run."""
        parts = []
        if self.max_speed_mm_s is not None:
            parts.append(f"peak command <= {self.max_speed_mm_s:g} mm/s")
        if self.fov_half_px is not None:
            parts.append(f"image |p| <= {self.fov_half_px[0]:g} / {self.fov_half_px[1]:g} px "
                         f"({self.fov_margin_px:g} px inside the image)")
        return "; ".join(parts) if parts else "none"


def hard_limits(base: Preset, max_speed_mm_s: float | None = None,
                fov_margin_px: float | None = FOV_MARGIN_PX) -> HardLimits:
    """The hard limits of a tune of ``base`` (PresetError: the Problem of a bad one).

    ``max_speed_mm_s`` None: the preset's robot.speed_limit_mm_s when it is set (> 0), else no
    speed limit; 0: no speed limit. ``fov_margin_px`` None: no field-of-view rule.
    """
    problems: list[str | Problem] = []
    if max_speed_mm_s is None:
        limit = base.robot.speed_limit_mm_s
        speed = limit if limit > 0.0 else None
    elif not (math.isfinite(max_speed_mm_s) and max_speed_mm_s >= 0.0):
        problems.append(Problem("max_speed_mm_s", f"{max_speed_mm_s:g}", "must be a finite "
                                "number >= 0 (0: no speed limit)", "--max-speed-mm-s"))
        speed = None
    else:
        speed = max_speed_mm_s if max_speed_mm_s > 0.0 else None
    half = None
    if fov_margin_px is not None:
        w, h = base.camera.image_size_px
        if not (math.isfinite(fov_margin_px) and 0.0 <= fov_margin_px < min(w, h) / 2):
            problems.append(Problem("fov_margin_px", f"{fov_margin_px:g}", f"must be >= 0 and "
                                    f"less than half the image's smaller side ({min(w, h) / 2:g}"
                                    f" px of camera.image_size_px = [{w}, {h}]); 'off' for no "
                                    "rule", "--fov-margin-px"))
        else:
            half = (w / 2 - fov_margin_px, h / 2 - fov_margin_px)
    if problems:
        raise PresetError(problems)
    return HardLimits(speed, fov_margin_px if half is not None else None, half)


def infeasible_cost(violation: float) -> float:
    """The cost of a parameter set whose worst run is ``violation`` out of the limits."""
    return INFEASIBLE_PX + violation


def is_feasible(cost: float) -> bool:
    """True for the cost of a parameter set that met every hard limit."""
    return cost < INFEASIBLE_PX


def cost_text(cost: float) -> str:
    """A cost for people: 4 digits; an infeasible one says so and by how much; "…" before the
    base preset's is known (NaN)."""
    if not math.isfinite(cost):
        return "…"
    if not is_feasible(cost):
        return f"infeasible (+{cost - INFEASIBLE_PX:.2g} over)"
    return f"{cost:.4g}"


class TuneInfeasible(Exception):
    """No parameter set met the hard limits; ``line`` is the one line saying the least violation
    found. Nothing is written."""

    def __init__(self, line: str, violation: float):
        super().__init__(line, violation)  # both in args: it pickles (a dashboard tune's child)
        self.line, self.violation = line, violation

    def __str__(self) -> str:
        return self.line


def infeasible_line(limits: HardLimits, sets: int, violation: float, breach: str) -> str:
    """The refusal of a tune whose best set breaks a hard limit (one line, in the core's words:
    the command line adds its flags that relax it, app/cli/problems.py)."""
    return (f"tune: no parameter set of the {sets} tried (the base included) met the hard limits "
            f"({limits.describe()}); the least violation found: {breach}")


#: A tuned value within this fraction of its range's width (in the search's scale: log10 for
#: log gains) from an end is "on a bound".
BOUND_TOL = 0.01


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


def dims_for(keys: Sequence[str],
             ranges: Mapping[str, tuple[float, float]] | None = None) -> list[Dim]:
    """Search dimensions from the fields' ui ranges, or ``ranges[key]`` (LO, HI) where given
    (log10 space for log fields; PresetError naming --range for a bad one)."""
    ranges = dict(ranges or {})
    unknown = [k for k in ranges if k not in keys]
    if unknown:
        raise PresetError([Problem("range", k, f"not one of the tuned keys ({', '.join(keys)}); "
                                   "tune it too, or drop its range", "--range") for k in unknown])
    dims = []
    for key in keys:
        model, name = _field(expand_key(key)[0])
        info = field_info(model, name)
        ui = info.get("ui")
        if not ui or not isinstance(info.get("default"), float):
            raise PresetError([f"{key}: not a tunable number (it has no ui range)"])
        lo, hi, log = float(ui["min"]), float(ui["max"]), bool(ui["log"])
        if key in ranges:
            lo, hi = (float(v) for v in ranges[key])
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi) or (log and lo <= 0):
                rule = "0 < LO < HI (a log-scaled gain)" if log else "LO < HI, both finite"
                raise PresetError([Problem("range", f"{key}={lo:g}:{hi:g}", f"must be {rule}",
                                           "--range")])
        if log:
            lo, hi = math.log10(lo), math.log10(hi)
        dims.append(Dim(key, lo, hi, log))
    return dims


def parse_ranges(items: Sequence[str]) -> dict[str, tuple[float, float]]:
    """``KEY=LO:HI`` texts (the CLI's --range) as {key: (LO, HI)} (PresetError naming a bad one)."""
    out: dict[str, tuple[float, float]] = {}
    for item in items:
        key, sep, rest = item.partition("=")
        lo_text, colon, hi_text = rest.partition(":")
        try:
            lo, hi = float(lo_text), float(hi_text)
        except ValueError:
            lo = hi = math.nan
        if not (sep and colon and key.strip()) or not (math.isfinite(lo) and math.isfinite(hi)):
            raise PresetError([Problem("range", item, "must be KEY=LO:HI with finite numbers, "
                                       "e.g. controller.*.r=1:3000", "--range")])
        out[key.strip()] = (lo, hi)
    return out


def on_bounds(values: Mapping[str, float], dims: Sequence[Dim],
              tol: float = BOUND_TOL) -> list[str]:
    """``KEY=lower`` / ``KEY=upper`` for each tuned value within ``tol`` of its range's width
    from an end (in the search's scale): the search may have wanted to go further."""
    out = []
    for d in dims:
        x = d.to_x(float(values[d.key]))
        width = d.hi - d.lo
        if x <= d.lo + tol * width:
            out.append(f"{d.key}=lower")
        elif x >= d.hi - tol * width:
            out.append(f"{d.key}=upper")
    return out


def range_text(d: Dim) -> str:
    """``KEY=LO:HI`` of a dimension, in the key's own units (what --range takes)."""
    return f"{d.key}={d.to_value(d.lo):.6g}:{d.to_value(d.hi):.6g}"


def bounds_hint(names: Sequence[str], dims: Sequence[Dim]) -> str:
    """One line naming the tuned keys on a bound and how to widen their ranges ("" if none)."""
    if not names:
        return ""
    by_key = {d.key: d for d in dims}
    parts = []
    for name in names:
        key, _, end = name.partition("=")
        d = by_key[key]
        value = d.to_value(d.lo if end == "lower" else d.hi)
        parts.append(f"{key} at its {end} bound {value:.4g}")
    now = ", ".join(range_text(by_key[n.partition("=")[0]]) for n in names)
    return (f"on a search bound: {', '.join(parts)}; the best may lie beyond: widen the range "
            f"with --range KEY=LO:HI (now {now})")


def progress_fraction(elapsed_s: float, budget_s: float, generation: int,
                      max_generations: int | None) -> float:
    """How far a search is: the budget used, or the generations done of ``max_generations``
    when that is nearer its end (either stops it)."""
    f = elapsed_s / budget_s if budget_s > 0 else 1.0
    if max_generations:
        f = max(f, generation / max_generations)
    return min(1.0, f)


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
    on_bounds: list[str] = field(default_factory=list)  # KEY=lower / KEY=upper (on_bounds)
    bounds_hint: str = ""  # the line naming them and the flag that widens their ranges
    fraction: float = 1.0  # of the search done at the end (progress_fraction)

    def final_progress(self) -> TuneProgress:
        """The search's end as a progress report: the figures the result line gives."""
        return TuneProgress(self.fraction, self.elapsed_s, self.generations, self.evaluations,
                            self.cost_after, self.cost_before)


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


def set_cost(costs: Sequence[float], violations: Sequence[float]) -> float:
    """The cost of one parameter set from its runs' costs and violations: the mean cost when
    every run is within the hard limits, else infeasible_cost of the worst violation."""
    worst = max(violations, default=0.0)
    return infeasible_cost(worst) if worst > 0.0 else float(np.mean(costs))


class Evaluator:
    """Costs of parameter vectors: one batch of (vectors x seeds) runs per call."""

    def __init__(self, data: dict, dims: Sequence[Dim], seeds: Sequence[int],
                 weights: CostWeights, executor: Executor | None = None,
                 chunk: int | None = None, limits: HardLimits = HardLimits()):
        self.dims, self.seeds, self.weights = list(dims), list(seeds), weights
        self.data = data  # the base preset's raw data, with the tuning duration
        self.executor, self.chunk = executor, chunk
        self.limits = limits
        self.evaluations = 0
        self.breaches: list[str] = []  # of the last call's rows: their worst run's breach

    def presets(self, values: dict[str, float], seed: int) -> Preset:
        return member_preset(self.data, values, seed)

    def values(self, x: Sequence[float]) -> dict[str, float]:
        return {d.key: d.to_value(v) for d, v in zip(self.dims, x)}

    def costs(self, xs: np.ndarray, progress: Callable[[float], object] | None = None) -> np.ndarray:
        """Cost of each row of xs (S, D) (:func:`set_cost` over the seeds): the population x
        seeds runs, in chunks, in this process or spread over the executor's workers."""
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
                any(d.metrics is not None and d.metrics.status == RunStatus.RUNNING.word
                    for d in done):
            raise _Stop
        per: list[list[float]] = [[] for _ in xs]
        viol: list[list[float]] = [[] for _ in xs]
        worst: list[tuple[float, str]] = [(0.0, "") for _ in xs]
        for d in done:
            j = d.index // n_seeds
            # an invalid point (e.g. j_hat = 0: no metrics) costs as a failed run
            per[j].append(self.weights.fail if d.metrics is None
                          else run_cost(d.metrics, self.weights))
            v = self.limits.violation(d.metrics)
            viol[j].append(v)
            if v > worst[j][0]:
                seed = self.seeds[d.index % n_seeds]
                worst[j] = (v, f"{self.limits.breaches(d.metrics)} (seed {seed})")
        self.breaches = [w for _, w in worst]
        self.evaluations += len(xs)
        return np.array([set_cost(c, v) for c, v in zip(per, viol)])


def tune(base: Preset, keys: Sequence[str] | None = None, seeds: Sequence[int] | None = None,
         budget_s: float = 60.0, duration_s: float | None = 30.0,
         weights: CostWeights | None = None, popsize: int = 4, rng_seed: int = 0,
         base_name: str = "", progress: Callable[[TuneProgress], object] | None = None,
         executor: Executor | None = None, max_generations: int | None = None,
         chunk: int | None = None, limits: HardLimits | None = None,
         ranges: Mapping[str, tuple[float, float]] | None = None) -> TuneResult:
    """Search the keys for the lowest mean cost over the seeds, within budget_s of wall time.

    ``progress(TuneProgress)`` is called often; when it returns True the search stops and the
    best found so far is returned. duration_s shortens each tuning run (None: the preset's own);
    it must leave a steady window after metrics.settle_s. seeds default to tuning_seeds(base, DEFAULT_SEEDS).
    ``executor`` spreads each generation's population x seeds over a cluster's workers (the same
    costs, so the same search, as in this process); ``max_generations`` ends the search after that
    many generations (a search that does not depend on the machine's speed, unlike the budget).
    ``limits``: the hard limits (default :func:`hard_limits` of ``base``); when the best set found
    breaks one, :class:`TuneInfeasible` is raised. ``ranges``: search ranges (LO, HI) of some
    keys in place of their fields' ui ranges. ``keys`` default to those the law names
    (:func:`default_keys`).
    """
    start = time.perf_counter()
    keys = default_keys(base) if keys is None else keys
    seeds = list(seeds) if seeds is not None else tuning_seeds(base, DEFAULT_SEEDS)
    dims = dims_for(keys, ranges)
    data = tuning_data(base, duration_s)
    weights = weights or CostWeights()
    limits = hard_limits(base) if limits is None else limits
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
    ev = Evaluator(data, dims, seeds, weights, executor, chunk, limits)
    base_cost = float(ev.costs(x0[None, :])[0])
    best = {"x": x0.copy(), "cost": base_cost, "breach": ev.breaches[0]}
    history = [(time.perf_counter() - start, base_cost)]
    state: dict[str, Any] = {"generation": 0, "stopped": False, "lost": None}

    def fraction() -> float:
        return progress_fraction(time.perf_counter() - start, budget_s, state["generation"],
                                 max_generations)

    def report(frac_in_batch: float = 0.0) -> bool:
        elapsed = time.perf_counter() - start
        info = TuneProgress(fraction(), elapsed, state["generation"],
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
            best.update(x=xs[j].copy(), cost=float(costs[j]), breach=ev.breaches[j])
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
    if not is_feasible(best["cost"]):
        raise TuneInfeasible(infeasible_line(limits, ev.evaluations, best["cost"] - INFEASIBLE_PX,
                                             best["breach"]), best["cost"] - INFEASIBLE_PX)
    elapsed = time.perf_counter() - start
    values = ev.values(best["x"])
    bounds = on_bounds(values, dims)
    provenance = TuneProvenance(
        base=base_name, gains=tuple(keys), seeds=tuple(int(s) for s in seeds),
        duration_s=float(duration_s if duration_s is not None else base.scenario.duration_s),
        budget_s=float(budget_s), elapsed_s=round(elapsed, 3), evaluations=ev.evaluations,
        cost_before=base_cost, cost_after=best["cost"], cost=weights.describe(),
        stopped=state["stopped"], **limits_record(limits, dims, bounds))
    data = to_dict(base)
    over = expand_values(values)
    over["meta.tuned"] = provenance.model_dump(mode="json")
    over["noise.seed"] = base.noise.seed
    tuned = preset_from_dict(data, "tune", over)
    # Its own description (not the base's claim): what changed, and the tune's figures.
    desc = (f"{derived_description(base, base_name or 'a preset', tuned)}; tuned: cost "
            f"{cost_text(base_cost)} -> {cost_text(best['cost'])} on seeds {list(seeds)}")
    tuned = with_description(tuned, desc)
    return TuneResult(tuned, base_cost, best["cost"], values, ev.evaluations,
                      state["generation"], elapsed, state["stopped"], history, state["lost"],
                      bounds, bounds_hint(bounds, dims), fraction())


def limits_record(limits: HardLimits, dims: Sequence[Dim], bounds: Sequence[str]) -> dict:
    """The hard limits, the search ranges and the keys on a bound, as TuneProvenance fields."""
    return {"max_speed_mm_s": limits.max_speed_mm_s, "fov_margin_px": limits.fov_margin_px,
            "ranges": tuple(range_text(d) for d in dims), "on_bounds": tuple(bounds)}


__all__ = ["AXIS_GAIN_KINDS", "BOUND_TOL", "FOV_MARGIN_PX", "INFEASIBLE_PX", "MAX_GENERATION_RUNS",
           "VIOLATION_CAP", "check_tune", "check_tune_size", "cost_text", "generation_runs",
           "CostWeights", "DEFAULT_GAINS", "DEFAULT_SEEDS", "default_keys", "Dim", "HardLimits",
           "TuneInfeasible", "TuneProgress", "TuneResult", "bounds_hint", "dims_for",
           "hard_limits", "is_feasible", "on_bounds", "parse_ranges", "progress_fraction",
           "run_cost", "set_cost", "tune", "tuning_seeds"]
