"""``sweep --png FILE``: the sweep's heat map as a picture, with its axes and colour bar.

The dashboard's own drawing (app/gui/widgets/heatmap.py: numpy and OpenCV, no matplotlib), so the
file shows what the Sweep folder shows: key 1 down the rows, key 2 across, each ticked with its
values, a colour bar in the metric's unit on the map's own range (log over a decade) or on a
fixed scale (``--png-colour-top``, ``--png-colour-bottom``: the dashboard's "Map colour top", so
two sweeps are compared on one scale), the best cell outlined; undefined cells (diverged, never
caught) crossed. A metric is the mean over the
seeds of the worse axis for per-axis metrics.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from handeye_core.files import atomic_writer
from handeye_core.sweep import GridAxis, SweepResult

from app.gui.widgets import heatmap

#: --png-metric choices: (column or per-axis stem, unit). Lower is better for each.
PNG_METRICS: dict[str, tuple[str, str]] = {
    "steady_rms_px": ("steady_rms_px", "px"), "steady_max_px": ("steady_max_px", "px"),
    "catch_up_s": ("catch_up_s", "s"), "final_error_px": ("final_error_px", "px"),
    "effort_rms_mm_s": ("effort_rms_mm_s", "mm/s"), "chatter_mm_s2": ("chatter_mm_s2", "mm/s2"),
}
PER_AXIS = ("steady_rms_px", "steady_max_px", "effort_rms_mm_s", "chatter_mm_s2")


def metric_grid(axes: list[GridAxis], seeds: list[int], rows: list[dict[str, Any]],
                metric: str) -> np.ndarray:
    """The metric on the grid (NaN where undefined), seeds averaged, worse axis of a pair."""
    result = SweepResult(axes, seeds, rows, [], ())
    if metric in PER_AXIS:
        with np.errstate(invalid="ignore"):
            return np.maximum(result.grid(f"{metric}_x"), result.grid(f"{metric}_y"))
    return result.grid(metric)


def write_png(path: str | Path, axes: list[GridAxis], seeds: list[int],
              rows: list[dict[str, Any]], metric: str,
              scale: heatmap.Scale | None = None) -> Path:
    """Draw the heat map of ``metric`` over a 1- or 2-key grid into ``path`` (atomically), on
    ``scale`` (default: the map's own range)."""
    import cv2

    grid = metric_grid(axes, seeds, rows, metric)
    best = None
    if np.isfinite(grid).any():
        best = tuple(int(i) for i in np.unravel_index(int(np.nanargmin(grid)), grid.shape))
    shape = grid.shape if grid.ndim == 2 else (grid.shape[0], 1)
    cell = max(10, min(48, 640 // max(shape[1], 1), 640 // max(shape[0], 1)))
    unit = PNG_METRICS[metric][1]
    img = heatmap.figure(grid, rows=axes[0].values,
                         cols=axes[1].values if len(axes) == 2 else None,
                         row_label=axes[0].key, col_label=axes[1].key if len(axes) == 2 else "",
                         unit=unit,
                         scale=scale or heatmap.auto_scale(grid), cell=cell, best=best)
    ok, data = cv2.imencode(".png", np.ascontiguousarray(img[:, :, ::-1]))
    if not ok:  # pragma: no cover - OpenCV always encodes an RGB uint8 image
        raise OSError(f"{path}: could not encode the PNG")
    with atomic_writer(Path(path), binary=True) as handle:
        handle.write(data.tobytes())
    return Path(path)
