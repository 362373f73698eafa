"""A heat map of a sweep metric as a uint8 RGB image (numpy only), plus its axis text.

Cells are ``cell`` pixels square; axis 1 of the grid runs down the rows (top = first value),
axis 2 across the columns (a 1-key sweep, on key 1 = the rows, is a single column). A colour bar
runs along the bottom, low (left) to high (right). Colours: a perceptual dark-blue ->
green -> yellow ramp (viridis anchors), low values dark, on a log scale when the finite values
span more than a decade. Undefined cells (NaN: diverged, never caught up) are drawn in a distinct
red-grey with a diagonal cross. The best (lowest) cell gets a white outline; the current gains a
white cross-hair at their position between the grid values (clamped to the map's edge).

:func:`figure` frames a map as a reader needs it: the axis values as ticks with the axes' names
and units, and a colour bar with its values and unit. Its :class:`Scale` may be fixed (a live map
that updates keeps its colours: yellow always means the same px); the text is drawn with OpenCV's
Hershey font (a dependency already), imported when a figure is first drawn.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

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


@dataclass(frozen=True)
class Scale:
    """The values the colour ramp spans: ``lo`` dark, ``hi`` yellow (beyond: clamped), in
    log10 when ``log``."""

    lo: float
    hi: float
    log: bool = False

    def to_unit(self, values: np.ndarray) -> np.ndarray:
        """Values to [0, 1] on this scale (non-finite to 0: the caller marks them)."""
        v = np.asarray(values, dtype=float)
        ok = np.isfinite(v) & (v > 0 if self.log else True)
        w = np.where(ok, v, self.lo)
        a, b, w = ((math.log10(self.lo), math.log10(self.hi), np.log10(np.maximum(w, 1e-300)))
                   if self.log else (self.lo, self.hi, w))
        t = (w - a) / (b - a) if b > a else np.zeros_like(w)
        return np.clip(np.where(np.isfinite(v), t, 0.0), 0.0, 1.0)

    def ticks(self, n: int = 5) -> list[tuple[float, float]]:
        """(position in [0, 1], value) of the bar's ticks: the ends, and between them ``n`` - 2
        even steps (linear) or the 1-3-10 values of each decade (log)."""
        if not self.log:
            return [(float(t), float(self.lo + t * (self.hi - self.lo)))
                    for t in np.linspace(0.0, 1.0, n)]
        a, b = math.log10(self.lo), math.log10(self.hi)
        inner = [m * 10.0 ** k for k in range(math.floor(a), math.ceil(b) + 1) for m in (1, 3)]
        values = [self.lo, *[v for v in inner if self.lo * 1.2 < v < self.hi / 1.2], self.hi]
        return [((math.log10(v) - a) / (b - a), v) for v in values]


def fixed_scale(top: float, bottom: float | None = None) -> Scale:
    """A fixed scale, so two maps' colours mean the same values: from ``bottom`` (dark) to
    ``top`` (yellow), log10 when bottom > 0 and the span is over a decade (as
    :func:`auto_scale`); without ``bottom``, the dashboard's "Map colour top": log from top / 100
    to top. The caller checks that bottom < top (and top > 0 without a bottom)."""
    if bottom is None:
        return Scale(top / 100.0, top, log=True)
    return Scale(bottom, top, bottom > 0 and top / bottom > 10.0)


def auto_scale(values: np.ndarray) -> Scale:
    """The scale of :func:`normalise`: the finite values' range, log10 over a decade."""
    v = np.asarray(values, dtype=float)
    ok = np.isfinite(v)
    if not ok.any():
        return Scale(0.0, 1.0)
    lo, hi = float(v[ok].min()), float(v[ok].max())
    return Scale(lo, hi if hi > lo else lo + 1.0, lo > 0 and hi / lo > 10.0)


def render(grid: np.ndarray, cell: int = 24, best: tuple[int, ...] | None = None,
           current: tuple[float, float] | None = None, scale: Scale | None = None) -> np.ndarray:
    """The (rows * cell, cols * cell, 3) uint8 image of a 1-D or 2-D grid of metric values.

    ``best`` is the (row, col) (or (col,) for 1-D) cell to outline; ``current`` the fractional
    (row, col) index of the current gains (``position_index``), drawn as a cross-hair;
    ``scale`` the colours' span (default: the grid's own range, :func:`normalise`).
    """
    g = np.asarray(grid, dtype=float)
    if g.ndim == 1:  # key 1 runs down the rows, as its name says
        g = g[:, None]
        best = None if best is None else (best[0], 0)
    rows, cols = g.shape
    t = normalise(g)[0] if scale is None else scale.to_unit(g)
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


_FONT_SCALE = 0.36  # Hershey simplex at about 8 px cap height: readable in a 260 px panel image
_INK = (40, 40, 40)


def _text_size(text: str) -> tuple[int, int]:
    import cv2

    (w, h), base = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, _FONT_SCALE, 1)
    return w, h + base


def _put(img: np.ndarray, text: str, x: int, y: int) -> None:
    """``text`` with its top-left corner at (x, y)."""
    import cv2

    _, h = _text_size(text)
    cv2.putText(img, text, (int(x), int(y + h - 3)), cv2.FONT_HERSHEY_SIMPLEX, _FONT_SCALE,
                _INK, 1, cv2.LINE_AA)


def _label(v: float) -> str:
    return f"{v:.3g}"


def _every(n: int, cell: int, widest: int) -> int:
    """Label every k-th of ``n`` cells so that labels ``widest`` px wide never overlap."""
    return max(1, math.ceil((widest + 4) / max(cell, 1)))


def figure(grid: np.ndarray, *, rows: Sequence[float], cols: Sequence[float] | None,
           row_label: str, col_label: str, unit: str, scale: Scale, cell: int = 24,
           best: tuple[int, ...] | None = None,
           current: tuple[float, float] | None = None) -> np.ndarray:
    """A labelled heat map: ``rows`` values down the left (top first, as the grid's rows),
    ``cols`` values along the bottom, each axis named, and a colour bar at the right with its
    values in ``unit`` on ``scale`` (values past its top are drawn at the top colour)."""
    body = render(grid, cell, best, current, scale)
    h, w = body.shape[:2]
    row_text = [_label(v) for v in rows]
    col_text = [_label(v) for v in (cols if cols is not None else [])]
    bar_text = [_label(v) for _, v in scale.ticks()]
    th = _text_size("0")[1]
    left = 6 + th + 4 + max(_text_size(t)[0] for t in row_text) + 4
    bottom = 4 + th + 4 + th + 4 if col_text else 4
    bar_w = 12
    right = max(10 + bar_w + 6 + max(_text_size(t)[0] for t in bar_text),
                10 + _text_size(unit)[0]) + 4
    top = th + 6  # the unit above the bar
    out = np.full((top + h + bottom, left + w + right, 3), 255, np.uint8)
    out[top:top + h, left:left + w] = body
    # row ticks (right-aligned beside the rows) and the rows' name, turned a quarter
    step = _every(len(row_text), cell, th)
    for i in range(0, len(row_text), step):
        tw, _ = _text_size(row_text[i])
        _put(out, row_text[i], left - 4 - tw, top + i * cell + (cell - th) // 2)
    name_w, _ = _text_size(row_label)
    strip = np.full((th + 2, name_w + 2, 3), 255, np.uint8)
    _put(strip, row_label, 1, 1)
    strip = np.rot90(strip)  # reads bottom to top
    y0 = top + max(0, (h - strip.shape[0]) // 2)
    hh = min(strip.shape[0], out.shape[0] - y0)
    out[y0:y0 + hh, 2:2 + strip.shape[1]] = strip[:hh]
    if col_text:
        widest = max(_text_size(t)[0] for t in col_text)
        step = _every(len(col_text), cell, widest)
        for j in range(0, len(col_text), step):
            tw, _ = _text_size(col_text[j])
            _put(out, col_text[j], left + j * cell + (cell - tw) // 2, top + h + 4)
        cw, _ = _text_size(col_label)
        _put(out, col_label, left + max(0, (w - cw) // 2), top + h + 4 + th + 4)
    # the colour bar: low at the bottom, high at the top, its ticks and unit
    x0 = left + w + 10
    ramp = colour_map(np.linspace(1.0, 0.0, max(h, 2)))
    out[top:top + h, x0:x0 + bar_w] = ramp[:, None, :]
    for (t, _), text in zip(scale.ticks(), bar_text):
        y = top + int(round((1.0 - t) * (h - 1)))
        out[y, x0 + bar_w:x0 + bar_w + 3] = _INK
        _put(out, text, x0 + bar_w + 6, min(max(y - th // 2, 0), out.shape[0] - th))
    _put(out, unit, x0, 1)
    return out
