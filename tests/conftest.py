"""Shared helpers for the tests."""

from __future__ import annotations

from typing import Any

import pytest

from handeye_core import presets
from handeye_core.params import Preset


def preset_with(base: Preset | None = None, **sections: dict[str, Any]) -> Preset:
    """A validated copy of ``base`` (default: the paper simulation) with sections updated."""
    data = presets.to_dict(base or Preset())
    for name, values in sections.items():
        node = data
        for part in name.split("__"):
            node = node[part]
        node.update(values)
    return Preset.model_validate(data)


@pytest.fixture
def paper() -> Preset:
    """The built-in paper-simulation preset."""
    return presets.load_builtin("paper-simulation")
