"""app.gui.widgets.heatmap: colours, undefined cells, best and current marks, positions on log axes."""

from __future__ import annotations

import numpy as np
import pytest

from app.gui.widgets import heatmap


def test_colour_map_runs_from_the_first_to_the_last_anchor() -> None:
    c = heatmap.colour_map(np.array([0.0, 1.0]))
    assert c.dtype == np.uint8
    assert tuple(c[0]) == (68, 1, 84) and tuple(c[1]) == (253, 231, 37)


def test_render_marks_undefined_best_and_current_cells() -> None:
    grid = np.array([[1.0, 2.0, np.nan], [4.0, 0.5, 3.0]])
    img = heatmap.render(grid, cell=10, best=(1, 1), current=(0.0, 2.0))
    assert img.shape == (20, 30, 3) and img.dtype == np.uint8
    assert tuple(img[2, 28]) == heatmap.UNDEFINED  # inside the NaN cell, off its cross
    assert tuple(img[0, 20]) == heatmap.CROSS  # the cross's corner
    assert tuple(img[10, 15]) == heatmap.MARK  # the best cell's outline
    assert tuple(img[5, 25]) == heatmap.MARK  # the cross-hair at row 0, column 2
    # Low is dark: the best cell's centre is darker than the worst one's.
    assert img[15, 15].sum() < img[15, 5].sum()


def test_a_1d_grid_is_one_column_the_rows_of_key_1() -> None:
    img = heatmap.render(np.array([3.0, 1.0, 2.0]), cell=8, best=(1,))
    assert img.shape == (24, 8, 3)
    assert tuple(img[8, 3]) == heatmap.MARK  # the best (second) cell's outline, row 2


def test_the_colour_bar_runs_low_to_high_under_the_map() -> None:
    img = heatmap.with_colour_bar(np.zeros((10, 50, 3), np.uint8))
    assert img.shape == (30, 50, 3)
    assert tuple(img[-1, 0]) == tuple(heatmap.colour_map(np.array(0.0)))
    assert tuple(img[-1, -1]) == tuple(heatmap.colour_map(np.array(1.0)))


def test_a_best_cell_on_the_edge_is_found() -> None:
    assert heatmap.on_edge((0, 2), (5, 5)) == [0]
    assert heatmap.on_edge((2, 4), (5, 5)) == [1]
    assert heatmap.on_edge((1, 1), (2, 2)) == []  # two points have no inside
    assert heatmap.on_edge((2, 2), (5, 5)) == []


def test_position_index_is_fractional_and_log_aware() -> None:
    assert heatmap.position_index([1.0, 10.0, 100.0], 10.0, log=True) == pytest.approx(1.0)
    assert heatmap.position_index([1.0, 10.0, 100.0], 1000.0, log=True) == pytest.approx(2.0)
    assert heatmap.position_index([0.0, 2.0], 0.5, log=False) == pytest.approx(0.25)


def test_a_figure_draws_its_cells_on_the_fixed_scale_with_ticks_and_a_bar() -> None:
    """On Scale(0.3, 30, log) a 3 px cell sits at log10(3 / 0.3) / log10(100) = 0.5 of the ramp,
    a 300 px one at the top (clamped), whatever else the grid holds."""
    import math

    cell = 30
    grid = np.array([[3.0, 300.0], [0.3, np.nan]])
    scale = heatmap.Scale(0.3, 30.0, log=True)
    img = heatmap.figure(grid, rows=[10.0, -10.0], cols=[-20.0, 20.0], row_label="pitch deg",
                         col_label="yaw deg", unit="px", scale=scale, cell=cell)
    want = {(0, 0): 0.5, (0, 1): 1.0, (1, 0): 0.0}
    colours = {k: tuple(heatmap.colour_map(np.array(t))) for k, t in want.items()}
    # find the cells by their colours: each one is a cell x cell block of one colour
    for (r, c), colour in colours.items():
        hit = np.all(img == colour, axis=2)
        ys, xs = np.nonzero(hit)
        assert len(ys) >= (cell - 4) ** 2, (r, c)
    y00 = np.nonzero(np.all(img == colours[(0, 0)], axis=2))[0].min()
    x00 = np.nonzero(np.all(img == colours[(0, 0)], axis=2))[1].min()
    assert tuple(img[y00 + cell + 5, x00 + 5]) == colours[(1, 0)]  # row 2 under row 1
    assert tuple(img[y00 + 5, x00 + cell + 5]) == colours[(0, 1)]  # column 2 right of column 1
    # the bar: a vertical ramp right of the map, its top the top colour, its bottom the lowest
    bar_x = x00 + 2 * cell + 15
    column = img[y00:y00 + 2 * cell, bar_x]
    assert tuple(column[0]) == tuple(heatmap.colour_map(np.array(1.0)))
    assert tuple(column[-1]) == tuple(heatmap.colour_map(np.array(0.0)))
    # ticks and names are drawn (dark ink) left of and under the map, and right of the bar
    assert (img[y00:y00 + 2 * cell, :x00 - 2] < 128).any()
    assert (img[y00 + 2 * cell + 2:, x00:x00 + 2 * cell] < 128).any()
    assert (img[y00:y00 + 2 * cell, bar_x + 12:] < 128).any()
    assert [round(v, 6) for _, v in scale.ticks()] == [0.3, 1.0, 3.0, 10.0, 30.0]
    assert [round(t, 6) for t, _ in scale.ticks()][2] == 0.5 and math.isclose(
        scale.ticks()[1][0], math.log10(1 / 0.3) / 2)
