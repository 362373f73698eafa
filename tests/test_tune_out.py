"""``tune --out`` writes a preset that tells the truth: an [expect] measured from the tuned run
(as the dashboard's Save), its own description, and the effort of the result against the base."""

from __future__ import annotations

import pytest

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


def _runs_of_the_tune(preset, seeds, duration_s):
    """Fresh runs of ``preset`` as the tune ran it: each tuning seed, the tuning run length."""
    from handeye_core.sim import simulate
    from handeye_core.sweep import with_values

    return [simulate(with_values(preset, {"noise.seed": s, "scenario.duration_s": duration_s}))
            .metrics for s in seeds]


def test_a_tune_with_a_speed_limit_returns_gains_whose_runs_keep_it(tmp_path, capsys) -> None:
    """The base (paper-simulation) commands about 380 mm/s: over the limit, it may not be
    returned; the tuned gains' fresh runs (its tuning seeds and length) peak under it."""
    limit = 300.0
    base = presets.load_builtin("paper-simulation")
    assert all(m.command_peak_mm_s > limit for m in _runs_of_the_tune(base, [1, 2], 12.0))
    out = tmp_path / "capped.toml"
    assert main(["tune", "paper-simulation", "--gains", "controller.*.k0", "--generations", "2",
                 "--seeds", "2", "--duration", "12", "--popsize", "3",
                 "--max-speed-mm-s", str(limit), "--out", str(out)]) == 0
    tuned = presets.load(out)
    assert tuned.meta.tuned.max_speed_mm_s == limit and tuned.meta.tuned.seeds == (1, 2)
    runs = _runs_of_the_tune(tuned, tuned.meta.tuned.seeds, tuned.meta.tuned.duration_s)
    assert all(m.command_peak_mm_s <= limit for m in runs), [m.command_peak_mm_s for m in runs]
    # the field-of-view rule (on by default) holds too: |p| inside the image less 10 px
    w, h = tuned.camera.image_size_px
    assert all(m.image_peak_px[0] <= w / 2 - 10 and m.image_peak_px[1] <= h / 2 - 10
               for m in runs)
    # the written [expect] bounds the peak command of the preset's own run
    assert tuned.expect.max_command_peak_mm_s is not None


def test_an_impossible_speed_limit_is_refused_with_the_least_violation(tmp_path, capsys) -> None:
    out = tmp_path / "never.toml"
    assert main(["tune", "paper-simulation", "--gains", "controller.*.k0", "--generations", "1",
                 "--seeds", "1", "--duration", "12", "--popsize", "3",
                 "--max-speed-mm-s", "0.001", "--out", str(out)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert not out.exists()
    line = err[-1]
    assert "--max-speed-mm-s 0.001" in line and "nothing written" in line, err
    # the least violation found is no worse than the base's own (the base competes)
    import re

    found = float(re.search(r"peak command ([0-9.e+]+) mm/s", line).group(1))
    base_peak = _runs_of_the_tune(presets.load_builtin("paper-simulation"), [1], 12.0)[0]
    assert 0.001 < found <= float(f"{base_peak.command_peak_mm_s:.3g}")


def test_a_gain_held_on_a_bound_of_its_range_is_named(tmp_path, capsys) -> None:
    """--range k0=1:2 (the base's 60 lies above it, so the search starts on the upper bound; a
    gain that small never catches the target in 12 s, so nothing beats it, and
    --write-unchanged writes it all the same): the result names the key, in the output with
    the flag that widens it and in [meta.tuned].on_bounds."""
    import math

    out = tmp_path / "bound.toml"
    assert main(["tune", "paper-simulation", "--gains", "controller.*.k0,controller.*.r",
                 "--range", "controller.*.k0=1:2", "--generations", "1", "--seeds", "1",
                 "--duration", "12", "--popsize", "3", "--write-unchanged",
                 "--out", str(out)]) == 0
    err = capsys.readouterr().err
    tuned = presets.load(out)
    k0 = tuned.controller.x.k0
    # independent of the code under test: within 1 % of the log range from its top
    at_top = math.log10(k0) >= math.log10(2.0) - 0.01 * math.log10(2.0)
    assert at_top
    assert "controller.*.k0=upper" in tuned.meta.tuned.on_bounds
    assert "controller.*.k0=1:2" in tuned.meta.tuned.ranges
    hint = next(line for line in err.splitlines() if line.startswith("on a search bound"))
    assert "controller.*.k0" in hint and "--range" in hint


def test_validate_fails_when_a_change_breaks_the_peak_command(tmp_path, capsys) -> None:
    """A saved [expect] holds the peak command measured on save; raising k0 tenfold raises the
    law's peak command (its NLSEF output scales with k0) past it, and validate says so."""
    from handeye_core.expect import measured_for_save
    from handeye_core.sim import simulate
    from handeye_core.sweep import with_values

    slow = presets.load_builtin("paper-simulation", {"controller.x.k0": 5.0,
                                                     "controller.y.k0": 5.0,
                                                     "scenario.duration_s": 12.0})
    saved, _ = measured_for_save(slow)
    path = tmp_path / "saved.toml"
    presets.save(saved, path)
    assert main(["validate", str(path)]) == 0
    fast = with_values(saved, {"controller.x.k0": 50.0, "controller.y.k0": 50.0})
    assert simulate(fast).metrics.command_peak_mm_s > saved.expect.max_command_peak_mm_s
    presets.save(fast, path)
    capsys.readouterr()
    assert main(["validate", str(path)]) == 1
    out = capsys.readouterr().out
    import re

    assert "FAIL" in out and re.search(r"max_command_peak_mm_s \S+ > \S+", out), out


@pytest.mark.parametrize("args, words", [
    (["--fov-margin-px", "300"], "--fov-margin-px 300: must be >= 0 and less than half"),
    (["--fov-margin-px", "-1"], "--fov-margin-px"),
    (["--max-speed-mm-s", "-5"], "--max-speed-mm-s"),
    (["--range", "k0"], "--range k0: must be KEY=LO:HI"),
    (["--range", "controller.*.k0=0:10"], "0 < LO < HI"),
    (["--range", "controller.*.k0=10:1"], "0 < LO < HI"),
    (["--range", "controller.*.r=1:10"], "not one of the tuned keys"),
])
@pytest.mark.parametrize("mode", [[], ["--over-poses"]])
def test_a_bad_limit_or_range_is_one_line_exit_2_and_nothing_runs(tmp_path, capsys, args, words,
                                                                   mode) -> None:
    out = tmp_path / "t.toml"
    assert main(["tune", "paper-simulation", *mode, "--gains", "controller.*.k0", *args,
                 "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and words in err[0], err
    assert not out.exists()


def test_a_tune_that_improved_nothing_says_so_and_writes_nothing(tmp_path, capsys) -> None:
    """A budget spent on the base preset alone finds nothing better: exit 1, no file; asked
    with --write-unchanged, the start preset's gains are written."""
    out = tmp_path / "tuned.toml"
    argv = ["tune", "paper-simulation", "--gains", "controller.*.k0", "--seeds", "1",
            "--duration", "11", "--budget-s", "0.01", "--out", str(out)]
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert "no improvement" in err and "nothing written" in err and "Traceback" not in err
    assert not out.exists()
    assert main([*argv, "--write-unchanged"]) == 0
    written = presets.load(out)
    assert written.controller == presets.load_builtin("paper-simulation").controller
