"""Parameter sweeps: a grid over dotted preset keys, times K noise seeds, run on the batch engine.

A grid axis is written ``KEY=START:STOP:N`` (N values, linearly spaced, both ends included) or
``KEY=log:START:STOP:N`` (geometrically spaced; START and STOP > 0). KEY is a dotted preset key
(``controller.x.k0``); ``controller.*.k0`` sets the same value on both axes (x and y). Values of
integer fields (``controller.substeps``, ``noise.seed``, ...) must come out whole.

The result has one row per grid point and seed: the grid values, the seed, then the metrics of
metrics.py (pairs split into ``_x`` and ``_y`` columns), see ``METRIC_COLUMNS``.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .batch import run_batch
from .metrics import Metrics
from .params import Preset
from .presets import PresetError, atomic_write_text, preset_from_dict, to_dict

#: Members per call of the batch engine (bounds the memory of a big sweep).
CHUNK = 1024


def _metric_columns() -> tuple[str, ...]:
    cols: list[str] = []
    for f in dataclasses.fields(Metrics):
        if f.name in ("extra", "diverge_reason"):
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
        if isinstance(value, list):
            out[f"{name}_x"], out[f"{name}_y"] = value
        elif name in METRIC_COLUMNS:
            out[name] = value
    return out


def expand_key(key: str) -> list[str]:
    """``controller.*.k0`` -> the x and y keys; any other key -> itself."""
    if "*" in key:
        if key.count("*") != 1 or not key.startswith("controller.*."):
            raise PresetError([f"{key}: '*' is only allowed as controller.*.NAME (both axes)"])
        return [key.replace("*", "x"), key.replace("*", "y")]
    return [key]


def expand_values(values: dict[str, Any]) -> dict[str, Any]:
    """Values by dotted key with ``controller.*.NAME`` set on both axes (see expand_key)."""
    return {k: v for key, v in values.items() for k in expand_key(key)}


@dataclass(frozen=True)
class GridAxis:
    """One swept key and its values."""

    key: str
    values: tuple[float, ...]
    log: bool = False


def parse_grid(spec: str) -> GridAxis:
    """``KEY=START:STOP:N`` or ``KEY=log:START:STOP:N`` into a GridAxis (PresetError if bad)."""
    key, sep, rhs = spec.partition("=")
    key = key.strip()
    parts = rhs.strip().split(":")
    log = bool(parts) and parts[0] == "log"
    if log:
        parts = parts[1:]
    bad = PresetError([f"--grid {spec}: must be KEY=START:STOP:N or KEY=log:START:STOP:N"])
    if not sep or not key or len(parts) != 3:
        raise bad
    try:
        start, stop, n = float(parts[0]), float(parts[1]), int(parts[2])
    except ValueError:
        raise bad from None
    if n < 1 or not (math.isfinite(start) and math.isfinite(stop)):
        raise PresetError([f"--grid {spec}: N must be >= 1 and START, STOP finite numbers"])
    if log and (start <= 0 or stop <= 0):
        raise PresetError([f"--grid {spec}: log spacing needs START > 0 and STOP > 0"])
    expand_key(key)
    values = np.geomspace(start, stop, n) if log else np.linspace(start, stop, n)
    if n == 1:
        values = np.array([start])
    return GridAxis(key, tuple(float(v) for v in values), log)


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
        vals = np.array([np.nan if r.get(metric) is None else float(r[metric]) for r in self.rows])
        full = np.full(int(np.prod(shape)) * len(self.seeds), np.nan)
        full[: vals.size] = vals
        cube = full.reshape(*shape, len(self.seeds))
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


def seeds_for(base: Preset, k: int) -> list[int]:
    """K noise seeds starting at the base preset's seed."""
    return [base.noise.seed + j for j in range(k)]


def sweep(base: Preset, axes: Sequence[GridAxis], seeds: Sequence[int] | None = None,
          progress: Callable[[float], object] | None = None) -> SweepResult:
    """Run the grid (row-major over ``axes``, the seeds innermost) on the batch engine.

    ``progress(fraction)`` is called during the run; when it returns True the sweep stops and the
    rows run so far are returned (``stopped`` set).
    """
    axes = list(axes)
    seeds = list(seeds) if seeds is not None else [base.noise.seed]
    keys = [a.key for a in axes]
    if len(set(keys)) != len(keys):
        raise PresetError([f"--grid: a key is given twice ({', '.join(keys)})"])
    data = to_dict(base)
    points = list(itertools.product(*(a.values for a in axes)))
    jobs: list[tuple[tuple[float, ...], int]] = [(pt, s) for pt in points for s in seeds]
    presets = []
    for pt, seed in jobs:
        values = {k: _cast(v) for k, v in zip(keys, pt)}
        values["noise.seed"] = seed
        presets.append(data_with_values(data, values))
    rows: list[dict[str, Any]] = []
    metrics: list[Metrics] = []
    stopped = False
    total = max(1, len(presets))
    for start in range(0, len(presets), CHUNK):
        chunk = presets[start:start + CHUNK]

        def report(frac: float, start: int = start, size: int = len(chunk)) -> object:
            return progress((start + frac * size) / total) if progress is not None else None

        result = run_batch(chunk, progress=report if progress is not None else None)
        for (pt, seed), m in zip(jobs[start:start + CHUNK], result.metrics):
            row: dict[str, Any] = dict(zip(keys, pt))
            row["seed"] = seed
            row.update(metric_row(m))
            rows.append(row)
            metrics.append(m)
        if any(m.status == "running" for m in result.metrics):
            stopped = True
            break
    columns = (*keys, "seed", *METRIC_COLUMNS)
    return SweepResult(axes, seeds, rows, metrics, columns, stopped)
