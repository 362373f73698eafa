"""Headless validation: every shipped preset loads, runs and meets its own [expect]."""

from __future__ import annotations

from pathlib import Path

import pytest

from handeye_core import presets
from handeye_core.metrics import check_expect
from handeye_core.sim import Simulation

FOLDER = Path(__file__).resolve().parent.parent / "presets"
FILES = sorted(FOLDER.glob("*.toml"))


def test_every_file_in_presets_is_a_builtin():
    assert sorted(p.stem for p in FILES) == presets.builtin_names()


@pytest.mark.parametrize("path", FILES, ids=[p.stem for p in FILES])
def test_preset_meets_its_expectations(path):
    preset = presets.load(path)
    assert preset.meta.description, "every shipped preset says what it is"
    checks = check_expect(Simulation(preset).run().metrics, preset.expect)
    assert len(checks) > 1 or preset.expect.diverges, "a preset must expect something"
    failed = [c for c in checks if not c.ok]
    assert not failed, failed
