"""The metrics table's differences against the pinned run and the tuner's cost
(app/gui/panels/metrics_table.py), checked against a hand computation from two runs' metrics."""

from __future__ import annotations

import dataclasses
import re

from handeye_core.presets import load_builtin
from handeye_core.sweep import with_values

from app.gui.panels.metrics_table import BETTER, WORSE, diff_cell, metrics_markdown
from app.runtime.runner import ReferenceView, Runner


def _row(table: str, label: str) -> list[str]:
    line = next(x for x in table.splitlines() if x.startswith(f"| {label} |"))
    return [c.strip() for c in line.split("|")[2:-1]]


def _signed(cell: str) -> list[tuple[float, str]]:
    """(value, colour) of each coloured difference in a cell."""
    out = []
    for colour, sign, mag in re.findall(r'color: (#\w+)">([+−±])([\d.e+-]+)<', cell):
        out.append(((-1.0 if sign == "−" else 1.0) * float(mag), colour))
    return out


def _finished(preset) -> "RunView":
    runner = Runner(preset)
    runner.set_speed(100.0)
    runner.play()
    while runner.view().status == "running":
        runner.tick(0.5)
    return runner.view()


def test_differences_and_marks_against_a_hand_computation() -> None:
    base = with_values(load_builtin("paper-simulation"), {"scenario.duration_s": 14.0})
    pinned = _finished(base)
    # A change judged against the pin: stiffer gains (the live run), the base pinned beside it.
    changed = _finished(with_values(base, {"controller.x.k0": 120.0, "controller.y.k0": 120.0}))
    view = dataclasses.replace(changed, reference=ReferenceView(
        t_pinned=pinned.t, rerun=False, status=pinned.status, rows=pinned.rows,
        history=pinned.history, metrics=pinned.metrics, changes=(), preset=pinned.preset))
    live, ref = view.metrics, view.reference.metrics
    table = metrics_markdown(live, view)
    heads = [c.strip() for c in table.splitlines()[2].split("|")[2:-1]]
    assert heads[heads.index("pinned") + 1] == "Δ vs pinned"
    at = heads.index("Δ vs pinned")
    # By hand: live - pinned, lower is better (green), higher worse (red).
    for label, attr in (("steady RMS e [px]", "steady_rms_px"),
                        ("chatter of u [mm/s²]", "chatter_mm_s2"),
                        ("effort RMS u [mm/s]", "effort_rms_mm_s")):
        got = _signed(_row(table, label)[at])
        for axis in (0, 1):
            want = getattr(live, attr)[axis] - getattr(ref, attr)[axis]
            value, colour = got[axis]
            assert abs(value - want) <= 1e-3 * max(abs(want), 1e-3) + 5e-3 * abs(want)
            assert colour == (BETTER if want < 0 else WORSE)
    # The tuner's cost by hand: mean steady RMS + 0.05 catch-up + 0.001 mean chatter (its weights).
    def cost(m) -> float:
        return (sum(m.steady_rms_px) / 2 + 0.05 * m.catch_up_s + 0.0 * sum(m.effort_rms_mm_s) / 2
                + 1e-3 * sum(m.chatter_mm_s2) / 2)

    cells = _row(table, "**tuner cost** [px]")
    assert abs(float(cells[0]) - cost(live)) < 5e-3 * cost(live)
    assert abs(float(cells[at - 1]) - cost(ref)) < 5e-3 * cost(ref)
    (value, colour), = _signed(cells[at])
    assert colour == (BETTER if cost(live) < cost(ref) else WORSE)
    assert "0.05 catch_up_s" in table and "0.001 chatter_mm_s2" in table  # the weights, named
    assert "Lower is better" in table


def test_a_difference_cell_signs_and_colours_by_the_rule() -> None:
    assert diff_cell(1.0, 1.5) == f'<span style="color: {BETTER}">−0.5</span>'
    assert diff_cell(2.0, 1.5) == f'<span style="color: {WORSE}">+0.5</span>'
    assert "±0" in diff_cell(1.5, 1.5)
    assert diff_cell(None, 1.0) == "—"


def _played(preset, seconds: float) -> "RunView":
    runner = Runner(preset)
    runner.play()
    for _ in range(int(round(seconds / 0.25))):
        runner.tick(0.25)
    return runner.view()


def test_before_the_steady_window_the_figures_say_settling_not_a_penalty() -> None:
    base = load_builtin("paper-simulation")  # settle_s = 10 s, a 60 s run
    view = _played(base, 2.0)
    assert view.t < base.metrics.settle_s
    table = metrics_markdown(view.metrics, view)
    for label in ("steady RMS e [px]", "steady max e [px]", "**tuner cost** [px]"):
        assert _row(table, label)[0] == "settling (until t = 10 s)", label
    assert "1e+03" not in table


def test_a_run_shorter_than_the_steady_window_says_so() -> None:
    base = load_builtin("paper-experiment")  # a step task of 10 s, settle 10 s, stops on reaching
    view = _finished(base)
    table = metrics_markdown(view.metrics, view)
    cell = _row(table, "**tuner cost** [px]")[0]
    assert cell.startswith("none: the run (10 s) ends before the steady window (t ≥ 10 s)")
    assert _row(table, "steady RMS e [px]")[0] == cell
    assert "1e+03" not in table


def test_a_pinned_run_of_another_set_up_gets_no_delta() -> None:
    base = with_values(load_builtin("paper-simulation"), {"scenario.duration_s": 12.0})
    other = _finished(with_values(base, {"scenario.circle.radius_px": 40.0}))
    live = _finished(base)
    view = dataclasses.replace(live, reference=ReferenceView(
        t_pinned=other.t, rerun=False, status=other.status, rows=other.rows,
        history=other.history, metrics=other.metrics, changes=(), preset=other.preset))
    table = metrics_markdown(view.metrics, view)
    assert "Δ vs pinned" not in table.splitlines()[2]
    assert "not comparable" in table and "scenario" in table
    assert _signed(table) == []  # no coloured difference anywhere


def test_a_speed_limit_shows_the_clipped_frames() -> None:
    base = with_values(load_builtin("paper-simulation"),
                       {"scenario.duration_s": 11.0, "robot.speed_limit_mm_s": 20.0})
    view = _finished(base)
    cells = _row(metrics_markdown(view.metrics, view), "clipped frames")
    clipped, frames = (int(x) for x in cells[0].split(" / "))
    assert frames == view.metrics.steps and 0 < clipped <= frames
    plain = _finished(with_values(base, {"robot.speed_limit_mm_s": 0.0}))
    assert "clipped frames" not in metrics_markdown(plain.metrics, plain)
