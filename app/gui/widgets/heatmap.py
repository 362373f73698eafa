"""A heat map of a sweep metric as a uint8 RGB image (numpy only), plus its axis text.

Cells are ``cell`` pixels square; axis 1 of the grid runs down the rows (top = first value),
axis 2 across the columns (a 1-key sweep, on key 1 = the rows, is a single column). A colour bar
runs along the bottom, low (left) to high (right). Colours: a perceptual dark-blue ->
green -> yellow ramp (viridis anchors), low values dark, on a log scale when the finite values
span more than a decade. Undefined cells (NaN: diverged, never caught up) are drawn in a distinct
red-grey with a diagonal cross. The best (lowest) cell gets a white outline; the current gains a
white cross-hair at their position between the grid values (clamped to the map's edge).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

#: viridis at 0, 0.25, 0.5, 0.75, 1 (enough anchors for a smooth ramp).
_ANCHORS = np.array([(68, 1, 84), (59, 82, 139), (33, 145, 140), (94, 201, 98), (253, 231, 37)],
                    dtype=float)
UNDEFINED = (120, 60, 60)
CROSS = (30, 20, 20)
MARK = (255, 255, 255)


def colour_map(t: np.ndarray) -> np.ndarray:
    """Values in [0, 1] (any shape) -> uint8 RGB (shape + (3,))."""
    t = np.clip(np.asarray(t, dtype=float), 0.0, 1.0) * (len(_ANCHORS) - 1)
    i = np.minimum(np.floor(t).astype(int), len(_ANCHORS) - 2)
    f = (t - i)[..., None]
    return np.round(_ANCHORS[i] * (1 - f) + _ANCHORS[i + 1] * f).astype(np.uint8)


def normalise(values: np.ndarray) -> tuple[np.ndarray, bool]:
    """Finite values to [0, 1] (log10 when positive and spanning > 1 decade); (t, log used)."""
    v = np.asarray(values, dtype=float)
    ok = np.isfinite(v)
    t = np.zeros_like(v)
    if not ok.any():
        return t, False
    lo, hi = float(v[ok].min()), float(v[ok].max())
    use_log = lo > 0 and hi / lo > 10.0
    w = np.log10(np.where(ok, v, 1.0)) if use_log else np.where(ok, v, 0.0)
    a, b = (math.log10(lo), math.log10(hi)) if use_log else (lo, hi)
    if b > a:
        t = (w - a) / (b - a)
    return np.where(ok, t, 0.0), use_log


def position_index(values: Sequence[float], x: float, log: bool) -> float:
    """Fractional index of ``x`` among sorted grid ``values`` (clamped to the ends)."""
    v = np.asarray(values, dtype=float)
    if len(v) == 1:
        return 0.0
    if log and x > 0 and (v > 0).all():
        v, x = np.log10(v), math.log10(x)
    order = np.argsort(v)
    return float(np.interp(x, v[order], np.arange(len(v))[order]))


def render(grid: np.ndarray, cell: int = 24, best: tuple[int, ...] | None = None,
           current: tuple[float, float] | None = None) -> np.ndarray:
    """The (rows * cell, cols * cell, 3) uint8 image of a 1-D or 2-D grid of metric values.

    ``best`` is the (row, col) (or (col,) for 1-D) cell to outline; ``current`` the fractional
    (row, col) index of the current gains (``position_index``), drawn as a cross-hair.
    """
    g = np.asarray(grid, dtype=float)
    if g.ndim == 1:  # key 1 runs down the rows, as its name says
        g = g[:, None]
        best = None if best is None else (best[0], 0)
    rows, cols = g.shape
    t, _ = normalise(g)
    rgb = colour_map(t)
    bad = ~np.isfinite(g)
    rgb[bad] = UNDEFINED
    img = np.repeat(np.repeat(rgb, cell, axis=0), cell, axis=1)
    # A diagonal cross on undefined cells, so they read as "no value", not as a colour.
    k = np.arange(cell)
    for r, c in zip(*np.nonzero(bad)):
        y0, x0 = r * cell, c * cell
        img[y0 + k, x0 + k] = CROSS
        img[y0 + k, x0 + cell - 1 - k] = CROSS
    if best is not None:
        r, c = best
        y0, x0 = r * cell, c * cell
        img[y0:y0 + cell, [x0, x0 + 1, x0 + cell - 2, x0 + cell - 1]] = MARK
        img[[y0, y0 + 1, y0 + cell - 2, y0 + cell - 1], x0:x0 + cell] = MARK
    if current is not None:
        cr, cc = current
        y = int(round((min(max(cr, 0.0), rows - 1) + 0.5) * cell))
        x = int(round((min(max(cc, 0.0), cols - 1) + 0.5) * cell))
        arm = max(4, cell // 2)
        h, w = img.shape[:2]
        img[max(0, y - 1):min(h, y + 1), max(0, x - arm):min(w, x + arm)] = MARK
        img[max(0, y - arm):min(h, y + arm), max(0, x - 1):min(w, x + 1)] = MARK
    return img


def colour_bar(width: int, height: int = 14) -> np.ndarray:
    """A (height, width, 3) strip of the colour map, low at the left, high at the right."""
    row = colour_map(np.linspace(0.0, 1.0, max(width, 2)))
    return np.repeat(row[None, :, :], height, axis=0)


def with_colour_bar(img: np.ndarray, gap: int = 6) -> np.ndarray:
    """``img`` with a colour bar under it (white gap), as wide as the image."""
    h, w = img.shape[:2]
    out = np.full((h + gap + 14, w, 3), 255, np.uint8)
    out[:h] = img
    out[h + gap:] = colour_bar(w)
    return out


def ticks(values: Sequence[float]) -> str:
    """Every axis value, one per cell, numbered from 1 like the cells."""
    return " · ".join(f"{i}: {x:.3g}" for i, x in enumerate(values, start=1))


def on_edge(index: Sequence[int], shape: Sequence[int]) -> list[int]:
    """The axes (0-based) along which cell ``index`` lies on the grid's first or last cell
    (axes of fewer than 3 cells have no inside, so they never count)."""
    return [a for a, (i, n) in enumerate(zip(index, shape)) if n >= 3 and i in (0, n - 1)]
