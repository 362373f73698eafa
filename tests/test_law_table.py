"""The parameters a law reads, named from the models, and their digest (law_table.py)."""

from __future__ import annotations

from handeye_core import law_table, presets
from handeye_core.controllers import controller_for
from handeye_core.laws.ladrc import LadrcAxisGains
from handeye_core.params import GAIN_NAMES


def test_the_fields_of_a_law_are_the_leaves_of_its_model() -> None:
    adrc = law_table.law_fields(controller_for("adrc"))
    assert adrc == [f"{axis}.{g}" for axis in ("x", "y") for g in GAIN_NAMES]
    ladrc = law_table.law_fields(controller_for("ladrc"))
    assert ladrc == ["discretisation", "feedforward"] + [f"{axis}.{g}" for axis in ("x", "y")
                                       for g in LadrcAxisGains.model_fields]


def test_the_digest_follows_what_the_law_reads_and_nothing_else() -> None:
    base = presets.load_builtin("paper-simulation")
    same = presets.load_builtin("paper-simulation", overrides={
        "noise.seed": 9, "scenario.duration_s": 3.0, "controller.ladrc.x.b0": 2.0})
    assert law_table.digest(same) == law_table.digest(base)
    for key, value in (("controller.y.k0", 61.0), ("controller.substeps", 2),
                       ("controller.kind", "ladrc"), ("sim.dt_s", 0.002)):
        other = presets.load_builtin("paper-simulation", overrides={key: value})
        assert law_table.digest(other) != law_table.digest(base), key
    assert law_table.law_table(base)["controller.x.j_hat"] == base.controller.x.j_hat
