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
