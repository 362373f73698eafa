"""The live metrics readout against the headless run of the same preset."""

from __future__ import annotations

import re

import pytest

from app.gui.panels.live import metrics_markdown
from app.runtime.runner import Runner
from handeye_core.presets import load_builtin
from handeye_core.sim import Simulation


def _cell(table: str, row: str) -> str:
    line = next(line for line in table.splitlines() if line.startswith(f"| {row} |"))
    return line.split("|")[2].strip()


def test_a_step_task_shows_when_it_was_reached_and_its_error():
    preset = load_builtin("paper-experiment")
    reference = Simulation(preset).run().metrics  # the headless run is the reference
    runner = Runner(preset)
    runner.play()
    for _ in range(100):
        runner.tick(0.5)
    view = runner.view()
    assert view.status == "reached"
    text = metrics_markdown(view.metrics, view)
    assert float(_cell(text, "reached at")) == pytest.approx(reference.reach_s)
    error = float(re.sub(r"[^\d.]", "", _cell(text, "error now")))
    assert error == pytest.approx(reference.final_error_px, rel=1e-2)


def test_a_circle_has_no_reach_row():
    runner = Runner(load_builtin("paper-simulation"))
    runner.play()
    runner.tick(0.2)
    view = runner.view()
    text = metrics_markdown(view.metrics, view)
    assert "reached at" not in text and "| error now |" in text
