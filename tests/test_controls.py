"""Labels of the generated controls come from the field's name and its unit in the model."""

from __future__ import annotations

import pytest

from app.gui.widgets.controls import label_of
from handeye_core.params import ArmParams, CameraParams, CircleParams, NoiseParams, ScenarioParams


@pytest.mark.parametrize("model,name,label", [
    (ScenarioParams, "duration_s", "duration (s)"),
    (CircleParams, "rate_rad_s", "rate (rad/s)"),
    (CameraParams, "delay_frames", "delay (frames)"),
    (ArmParams, "joint_speed_limit_deg_s", "joint speed limit (deg/s)"),
    (NoiseParams, "seed", "seed"),  # unit "1": no unit shown
    (ScenarioParams, "kind", "kind"),
])
def test_label_is_the_name_with_its_model_unit(model, name, label):
    assert label_of(model, name) == label
