"""Parameter sweeps: a grid over dotted preset keys, times K noise seeds, run on the batch engine.

A grid axis is written ``KEY=START:STOP:N`` (N values, linearly spaced, both ends included) or
``KEY=log:START:STOP:N`` (geometrically spaced; START and STOP > 0). KEY is a dotted preset key
(``controller.x.k0``); ``controller.*.k0`` sets the same value on both axes (x and y). Values of
integer fields (``controller.substeps``, ``noise.seed``, ...) must come out whole.

The result has one row per grid point and seed: the grid values, the seed, then the metrics of
metrics.py (pairs split into ``_x`` and ``_y`` columns), see ``METRIC_COLUMNS``. ``noise.seed`` may
itself be an axis, with one seed per point (then there is no separate seed column).

``iter_sweep`` runs the grid lazily in chunks of the batch engine (handeye_core.execution), in
this process or on a cluster, so a big grid never holds more than the chunks in flight; ``sweep``
collects every row (for grids that fit in memory).
"""

from __future__ import annotations

import csv
import dataclasses
import io
import itertools
import math
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from .errors import PresetError, Problem
from .execution import Executor, ExecutorLost, Member, Runs
from .files import atomic_write_text
from .laws import gains_refusal
from .limits import (BATCH_STEPS_PER_S, MAX_JOB_STEPS, MAX_RUN_STEPS, MAX_SWEEP_RUNS,
                     check_runs, check_steps, run_steps, size_label, weighted_steps)
from .metrics import Metrics, steady_window_problem
from .params import Preset
from .presets import preset_from_dict, to_dict
from .status import RunStatus

def _metric_columns() -> tuple[str, ...]:
    cols: list[str] = []
    for f in dataclasses.fields(Metrics):
        if f.name in ("extra", "diverge_reason", "events"):  # events: one per [[disturbance]]
            continue
        if f.type == "Pair":
            cols += [f"{f.name}_x", f"{f.name}_y"]
        else:
            cols.append(f.name)
    return tuple(cols)


#: The metric columns of a sweep row, derived from metrics.Metrics (pairs as _x, _y).
METRIC_COLUMNS: tuple[str, ...] = _metric_columns()


def metric_row(m: Metrics) -> dict[str, Any]:
    """The metrics of one run as a flat dict over METRIC_COLUMNS (None where undefined)."""
    out: dict[str, Any] = {}
    for name, value in m.to_dict().items():
        if name not in METRIC_COLUMNS and f"{name}_x" not in METRIC_COLUMNS:
            continue
        if isinstance(value, list):
            out[f"{name}_x"], out[f"{name}_y"] = value
        elif name in METRIC_COLUMNS:
            out[name] = value
    return out


def expand_key(key: str) -> list[str]:
    """A key with ``*`` in place of an image axis (``controller.*.k0``, ``controller.pid.*.kp``)
    -> its x and y keys; any other key -> itself."""
    if "*" in key:
        parts = key.split(".")
        if key.count("*") != 1 or "*" not in parts or parts[0] != "controller" \
                or parts.index("*") in (0, len(parts) - 1):
            raise PresetError([f"{key}: '*' is only allowed in place of an image axis of a "
                               f"controller table, as controller.*.NAME or "
                               f"controller.KIND.*.NAME (both axes)"])
        return [key.replace("*", "x"), key.replace("*", "y")]
    return [key]


def expand_values(values: dict[str, Any]) -> dict[str, Any]:
    """Values by dotted key with ``controller.*.NAME`` set on both axes (see expand_key)."""
    return {k: v for key, v in values.items() for k in expand_key(key)}


@dataclass(frozen=True)
class GridAxis:
    """One swept key and its ``n`` values from ``start`` to ``stop`` (linear, or geometric when
    ``log``). ``len(axis)`` and :meth:`value_at` need no values; ``values`` builds them (once), so
    a grid is sized, checked and sampled before any of it is allocated."""

    key: str
    start: float
    stop: float
    n: int
    log: bool = False

    def __len__(self) -> int:
        return self.n

    @cached_property
    def values(self) -> tuple[float, ...]:
        """Every value (numpy's linspace / geomspace; the start alone when n is 1)."""
        if self.n == 1:
            return (float(self.start),)
        space = np.geomspace if self.log else np.linspace
        return tuple(float(v) for v in space(self.start, self.stop, self.n))

    def value_at(self, i: int) -> float:
        """``values[i]`` without building the values."""
        if "values" in self.__dict__ or self.n <= 65:
            return self.values[i]
        return _spaced(self.start, self.stop, self.n, i, self.log)

    @property
    def lowest(self) -> float:
        return min(self.start, self.stop)

    @property
    def highest(self) -> float:
        return max(self.start, self.stop)


def _spaced(start: float, stop: float, n: int, i: int, log: bool) -> float:
    """Value i of linspace / geomspace(start, stop, n), by numpy's own formula, ends exact."""
    if i in (0, n - 1):
        return float(start if i == 0 else stop)
    if log:
        a, b = np.log10(start), np.log10(stop)
        return float(np.power(10.0, i * ((b - a) / (n - 1)) + a))
    return float(i * ((stop - start) / (n - 1)) + start)


#: Most values of one grid axis (a bound on what a typo can ask for; the grid's runs and steps
#: are checked against their own limits).
MAX_AXIS_VALUES = 10**9


def parse_grid(spec: str) -> GridAxis:
    """``KEY=START:STOP:N`` or ``KEY=log:START:STOP:N`` into a GridAxis (PresetError if bad).
    No value is built here (see GridAxis)."""
    key, sep, rhs = spec.partition("=")
    key = key.strip()
    parts = rhs.strip().split(":")
    log = bool(parts) and parts[0] == "log"
    if log:
        parts = parts[1:]
    def refused(rule: str) -> PresetError:
        return PresetError([Problem("grid", spec, rule, "--grid")])

    bad = refused("must be KEY=START:STOP:N or KEY=log:START:STOP:N")
    if not sep or not key or len(parts) != 3:
        raise bad
    try:
        start, stop, n = float(parts[0]), float(parts[1]), int(parts[2])
    except ValueError:
        raise bad from None
    if n < 1 or not (math.isfinite(start) and math.isfinite(stop)):
        raise refused("N must be >= 1 and START, STOP finite numbers")
    if n > MAX_AXIS_VALUES:
        raise refused(f"{n:.3g} values on one axis; at most {MAX_AXIS_VALUES:.0e}")
    if log and (start <= 0 or stop <= 0):
        raise refused("log spacing needs START > 0 and STOP > 0")
    expand_key(key)
    return GridAxis(key, start, stop, n, log)


def _cast(value: float) -> float | int:
    return int(value) if float(value).is_integer() and abs(value) < 2**53 else value


def data_with_values(data: dict[str, Any], values: dict[str, Any], source: str = "sweep") -> Preset:
    """Raw preset data with dotted keys set (``controller.*.k`` on both axes), validated."""
    return preset_from_dict(data, source, expand_values(values))


def with_values(base: Preset, values: dict[str, Any], source: str = "sweep") -> Preset:
    """The base preset with dotted keys set (``controller.*.k`` on both axes); validated."""
    return data_with_values(to_dict(base), values, source)


@dataclass
class SweepResult:
    """Rows of a sweep: ``columns`` names the fields of every row dict."""

    axes: list[GridAxis]
    seeds: list[int]
    rows: list[dict[str, Any]]
    metrics: list[Metrics]
    columns: tuple[str, ...]
    stopped: bool = False

    def grid(self, metric: str, reduce: Callable[[np.ndarray], float] = np.nanmean) -> np.ndarray:
        """One metric column on the grid, shape (len(axis 1), len(axis 2), ...), seeds reduced.

        Undefined values (a diverged run) are NaN; by default the seeds are averaged.
        """
        shape = tuple(len(a.values) for a in self.axes)
        cube = np.full((*shape, len(self.seeds)), np.nan)
        where = [{v: i for i, v in enumerate(a.values)} for a in self.axes]
        seed_at = {s: i for i, s in enumerate(self.seeds)}
        for r in self.rows:  # placed by their values: a stopped sweep may lack any row
            if r.get(metric) is not None:
                idx = tuple(w[r[a.key]] for w, a in zip(where, self.axes))
                cube[(*idx, seed_at[r["seed"]])] = float(r[metric])
        with np.errstate(all="ignore"):
            return np.apply_along_axis(lambda v: reduce(v) if np.isfinite(v).any() else np.nan,
                                       -1, cube)

    def write_csv(self, path: str | Path) -> None:
        """Write the rows as CSV (empty cells where a metric is undefined), atomically."""
        buf = io.StringIO()
        writer = csv.DictWriter(buf, fieldnames=list(self.columns), lineterminator="\n")
        writer.writeheader()
        for row in self.rows:
            writer.writerow({k: ("" if v is None else v) for k, v in row.items()})
        atomic_write_text(path, buf.getvalue())


def seeds_for(base: Preset, k: int) -> range:
    """K noise seeds starting at the base preset's seed (a range: nothing built for a big K)."""
    return range(base.noise.seed, base.noise.seed + k)


SEED_KEY = "noise.seed"


def check_sweep(base: Preset, axes: Sequence[GridAxis], seeds: Sequence[int],
                steady_metric: str | None = None, source: str = "") -> None:
    """Refuse a sweep that cannot work (PresetError, one line per problem), before it runs.

    A key given twice; ``noise.seed`` as an axis beside several seeds (both set the seed); an
    axis over the gains of another tunable law than the preset's (the ADRC's controller.x /
    controller.y, controller.pid...: laws.gains_refusal; every run would be the same); and, when the result shown is a steady metric
    (``steady_metric``, the dashboard's heatmap), runs that end before metrics.settle_s. The
    command line and the dashboard both call this (and iter_sweep does), and word its Problems
    (fields "grid" and "scenario.duration_s") each in its own words.
    """
    problems = []
    keys = [a.key for a in axes]
    if len(set(keys)) != len(keys):
        problems.append(Problem("grid", ", ".join(keys), "a key is given twice", "--grid"))
    if SEED_KEY in keys and len(seeds) > 1:
        problems.append(Problem("grid", SEED_KEY, f"conflicts with {len(seeds)} seeds (both set "
                                "the noise seed); sweep it with one seed, or drop that axis",
                                "--grid"))
    refusals = [gains_refusal(base.controller.kind, key, f"a sweep of {key}", source)
                for key in keys]
    problems += [p for p in refusals if p][:1]
    if steady_metric is not None:
        problems.append(steady_window_problem(
            base.scenario.duration_s, base.metrics.settle_s,
            f"every cell of {steady_metric!r} would be undefined", source,
            "scenario.duration_s", ""))
    if any(problems):
        raise PresetError([p for p in problems if p])


def count_runs(axes: Sequence[GridAxis], seeds: Sequence[int]) -> int:
    """How many runs a sweep makes: the product of the axis lengths times the seeds."""
    n = 1 if any(a.key == SEED_KEY for a in axes) else len(seeds)
    for a in axes:
        n *= len(a)
    return n


DURATION_KEY, DT_KEY = "scenario.duration_s", "sim.dt_s"
#: Duration x step values summed exactly up to this many pairs; beyond, bounded by the longest run.
_EXACT_PAIRS = 10_000


def _run_lengths(base: Preset, axes: Sequence[GridAxis]) -> tuple[int, int]:
    """(steps of all the duration x dt combinations, steps of the longest run), counted from the
    axes' ends and lengths (exact for small axes). Run after validate_axes: every step is > 0."""
    dur = next((a for a in axes if a.key == DURATION_KEY), None)
    dt = next((a for a in axes if a.key == DT_KEY), None)
    n_dur, n_dt = (len(dur) if dur else 1), (len(dt) if dt else 1)
    longest_s = dur.highest if dur else base.scenario.duration_s
    longest = run_steps(longest_s, dt.lowest if dt else base.sim.dt_s) if longest_s > 0 else 1
    if n_dur * n_dt <= _EXACT_PAIRS:
        ds = dur.values if dur else (base.scenario.duration_s,)
        ts = dt.values if dt else (base.sim.dt_s,)
        total = sum(run_steps(d, t) for d in ds if d > 0 for t in ts if t > 0)
    else:
        total = n_dur * n_dt * longest
    return total, longest


def sweep_steps(base: Preset, axes: Sequence[GridAxis], n_seeds: int) -> int:
    """Integration steps of a whole sweep (exact over small duration and dt axes), counted
    without building the grid; an image-mode base's camera frames weigh their render and
    detection (limits.weighted_steps)."""
    others = 1 if any(a.key == SEED_KEY for a in axes) else n_seeds
    for a in axes:
        if a.key not in (DURATION_KEY, DT_KEY):
            others *= len(a)
    return weighted_steps(base, others * _run_lengths(base, axes)[0])


def check_sweep_size(base: Preset, axes: Sequence[GridAxis], n_seeds: int, what: str = "sweep",
                     max_steps: float = MAX_JOB_STEPS, max_runs: float = MAX_SWEEP_RUNS,
                     max_run_steps: float = MAX_RUN_STEPS) -> int:
    """Refuse a sweep too large (PresetError: its size and the flag), before anything is built;
    returns its runs. Call it after check_sweep and validate_axes (which samples the axes without
    building them). The same limits for the command line and the dashboard."""
    runs = count_runs(axes, range(n_seeds))
    check_runs(what, runs, max_runs)
    longest = weighted_steps(base, _run_lengths(base, axes)[1])
    check_steps(size_label(f"{what}: its longest run", base), longest, max_run_steps,
                BATCH_STEPS_PER_S, allow="--max-run-steps")
    check_steps(size_label(f"{what} ({runs:.3g} runs)", base), sweep_steps(base, axes, n_seeds),
                max_steps, BATCH_STEPS_PER_S)
    return runs


def iter_jobs(axes: Sequence[GridAxis],
              seeds: Sequence[int]) -> Iterator[tuple[tuple[float, ...], int | None]]:
    """The (grid point, seed) pairs of a sweep, lazily, row-major with the seeds innermost.

    The seed is None when ``noise.seed`` is itself a grid axis (the point sets it).
    """
    seed_list: Sequence[int | None] = [None] if any(a.key == SEED_KEY for a in axes) else seeds
    for point in itertools.product(*(a.values for a in axes)):
        for seed in seed_list:
            yield point, seed


def point_values(keys: Sequence[str], point: Sequence[float], seed: int | None) -> dict[str, Any]:
    """The dotted-key overrides of one sweep run: the point's values (both axes for
    ``controller.*``) and its seed (None: the point sets ``noise.seed`` itself)."""
    values: dict[str, Any] = {k: _cast(v) for k, v in zip(keys, point)}
    if seed is not None:
        values[SEED_KEY] = seed
    return expand_values(values)


def validate_axes(base: Preset, axes: Sequence[GridAxis], samples: int = 65) -> None:
    """Check each axis's values on their own against the base preset (PresetError if bad).

    An axis of up to ``samples`` values is checked whole; a longer one at both ends and at
    ``samples`` evenly spaced values (ranges are intervals, so the ends bound every value; the
    samples catch, e.g., non-whole values of an integer key). A bad key or value is so reported
    before anything runs, at a cost that does not grow with the grid.
    """
    data = to_dict(base)
    for axis in axes:
        n = len(axis)
        picks = range(n) if n <= samples else sorted({round(i * (n - 1) / (samples - 1))
                                                       for i in range(samples)})
        for i in picks:
            data_with_values(data, {axis.key: _cast(axis.value_at(i))})


@dataclass(frozen=True)
class SweepRun:
    """One finished run of a sweep: its grid point, its noise seed and its metrics."""

    point: tuple[float, ...]
    seed: int
    metrics: Metrics


def iter_sweep(base: Preset, axes: Sequence[GridAxis], seeds: Sequence[int] | None = None,
               progress: Callable[[float], object] | None = None,
               executor: Executor | None = None, chunk: int | None = None) -> Iterator[SweepRun]:
    """Run the grid lazily, in chunks of the batch engine (handeye_core.execution), in this
    process or on ``executor`` (a cluster); yield every finished run in grid order.

    Only the chunks in flight exist at a time, so memory does not grow with the grid.
    ``progress(fraction)`` is called during the run; when it returns True the work stops and the
    iteration ends after the runs finished so far (a run cut short is not yielded). An invalid
    grid point raises PresetError naming the field and the rule.
    """
    axes = list(axes)
    seeds = list(seeds) if seeds is not None else [base.noise.seed]
    check_sweep(base, axes, seeds)
    keys = [a.key for a in axes]
    data = to_dict(base)
    members = (Member(data, point_values(keys, pt, seed), "sweep")
               for pt, seed in iter_jobs(axes, seeds))
    runs = Runs(members, executor, count_runs(axes, seeds), progress, chunk)
    index = iter_jobs(axes, seeds)
    position = 0
    for done in runs:
        if done.metrics is None:
            raise PresetError([done.problem])
        while position <= done.index:  # skip the points a stopped cluster run lacks
            pt, seed = next(index)
            position += 1
        if done.metrics.status == RunStatus.RUNNING.word:  # cut short by a stop: not a result
            continue
        yield SweepRun(pt, seed if seed is not None else int(pt[keys.index(SEED_KEY)]),
                       done.metrics)
    if runs.lost is not None:  # the finished runs were yielded: the caller writes them
        raise ExecutorLost(runs.lost)


def sweep_row(keys: Sequence[str], point: Sequence[float], seed: int, m: Metrics) -> dict[str, Any]:
    """One CSV row of a sweep: the grid values, the seed, then the metrics."""
    row: dict[str, Any] = dict(zip(keys, point))
    if SEED_KEY not in keys:  # else the grid's own noise.seed column holds it
        row["seed"] = seed
    row.update(metric_row(m))
    return row


def sweep_columns(axes: Sequence[GridAxis]) -> tuple[str, ...]:
    """The columns of a sweep's rows."""
    keys = [a.key for a in axes]
    return (*keys, *(() if SEED_KEY in keys else ("seed",)), *METRIC_COLUMNS)


def sweep(base: Preset, axes: Sequence[GridAxis], seeds: Sequence[int] | None = None,
          progress: Callable[[float], object] | None = None, executor: Executor | None = None,
          chunk: int | None = None) -> SweepResult:
    """Run the grid (row-major over ``axes``, the seeds innermost) and collect every row.

    The runs go through :func:`iter_sweep` (here or on ``executor``; the rows are the same either
    way). When ``progress`` returns True the sweep stops and the rows finished so far are returned
    (``stopped`` set). For grids too big to hold, iterate :func:`iter_sweep` instead.
    """
    axes = list(axes)
    seeds = list(seeds) if seeds is not None else [base.noise.seed]
    keys = [a.key for a in axes]
    rows: list[dict[str, Any]] = []
    metrics: list[Metrics] = []
    for run in iter_sweep(base, axes, seeds, progress, executor, chunk):
        rows.append(sweep_row(keys, run.point, run.seed, run.metrics))
        metrics.append(run.metrics)
    stopped = len(rows) < count_runs(axes, seeds)
    grid_seeds = seeds if SEED_KEY not in keys else [base.noise.seed]
    return SweepResult(axes, grid_seeds, rows, metrics, sweep_columns(axes), stopped)
