"""``tune --out`` writes a preset that tells the truth: an [expect] measured from the tuned run
(as the dashboard's Save), its own description, and the effort of the result against the base."""

from __future__ import annotations

from handeye_core import presets
from handeye_core.params import GAIN_NAMES

from app.cli import main

# A slow start (k0 a third of the paper's), so even a short search finds much faster gains.
SLOW = ["--set", "controller.x.k0=20", "--set", "controller.y.k0=20"]


def test_tune_out_then_validate_fails_when_the_base_gains_come_back(tmp_path, capsys) -> None:
    out = tmp_path / "tuned.toml"
    assert main(["tune", "paper-simulation", *SLOW, "--gains", "controller.*.k0",
                 "--generations", "3", "--seeds", "1", "--duration", "14",
                 "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "effort of the preset's own run" in err and "peak" in err and "RMS" in err
    tuned = presets.load(out)
    base = presets.load_builtin("paper-simulation", {"controller.x.k0": 20.0,
                                                     "controller.y.k0": 20.0})
    assert tuned.controller.x.k0 != 20.0
    # Measured from the tuned run (not the base's loose 9 s): validate passes as written...
    assert tuned.expect != base.expect
    assert "[expect] measured on save by a fresh headless run" in out.read_text()
    assert tuned.meta.description.startswith("based on paper-simulation: x.k0 20 → ")
    assert "Section 4.1" not in tuned.meta.description
    assert main(["validate", str(out)]) == 0
    # ...and fails once the tuned gains are replaced by the base's.
    data = presets.to_dict(tuned)
    for axis in ("x", "y"):
        for name in GAIN_NAMES:
            data["controller"][axis][name] = getattr(getattr(base.controller, axis), name)
    back = tmp_path / "base-gains.toml"
    presets.save(presets.preset_from_dict(data), back)
    capsys.readouterr()
    assert main(["validate", str(back)]) == 1
    assert "FAIL" in capsys.readouterr().out


def test_tune_honours_the_speed_limit(tmp_path, capsys) -> None:
    from handeye_core.tune import CostWeights, summary_cost
    from handeye_core.sim import simulate

    preset = presets.load_builtin("paper-simulation")
    m = simulate(preset).metrics
    peak = max(m.effort_max_mm_s)
    free = CostWeights()
    capped = CostWeights(max_effort_mm_s=peak * 0.9)
    assert summary_cost(m, free) < free.fail
    assert summary_cost(m, capped) == capped.fail  # over the limit: costs as a failed run
    assert summary_cost(m, CostWeights(max_effort_mm_s=peak * 1.1)) == summary_cost(m, free)
