"""Preset files: round trip, overrides, atomic save, safe names and every kind of bad input."""

from __future__ import annotations

import os
import tomllib

import pytest

from handeye_core import presets
from handeye_core.params import GAIN_NAMES, Preset

GOOD = presets.builtin_text("paper-simulation")


def _problems(text: str, source: str = "presets/x.toml", **kw) -> list[str]:
    with pytest.raises(presets.PresetError) as info:
        presets.loads(text, source, **kw)
    return info.value.problems


def test_round_trip_of_every_builtin(tmp_path):
    for name in presets.builtin_names():
        p = presets.load_builtin(name)
        path = tmp_path / f"{name}.toml"
        presets.save(p, path)
        assert presets.load(path) == p
        assert presets.loads(presets.dumps(p)) == p


def test_the_issue_example_error_line():
    bad = GOOD.replace("delta0 = 0.1", "delta0 = -1.0", 1)
    assert _problems(bad) == ["presets/x.toml: controller.x.delta0: must be > 0 (got -1.0)"]


@pytest.mark.parametrize("old,new,expected", [
    ("alpha0 = 0.5", "alpha0 = 1.5", "controller.x.alpha0: must be <= 1 (got 1.5)"),
    ("alpha0 = 0.5", "alpha0 = 0.0", "controller.x.alpha0: must be > 0 (got 0.0)"),
    ("j_hat = 0.9", "j_hat = 0.0", "controller.x.j_hat: must not be 0"),
    ("r = 30.0", "r = nan", "controller.x.r: must be a finite number (got nan)"),
    ("k0 = 60.0", "k0 = inf", "controller.x.k0: must be a finite number (got inf)"),
    ("k0 = 60.0", 'k0 = "fast"', "controller.x.k0: must be a number (got 'fast')"),
    ("seed = 0", "seed = 1.5", "noise.seed: must be a whole number (got 1.5)"),
    ("dt_s = 0.001", "dt_s = -0.001", "sim.dt_s: must be > 0 (got -0.001)"),
    ('kind = "circle"', 'kind = "spiral"', "scenario.kind: must be one of"),
    ("k0 = 60.0", "k0 = 60.0\nkp = 1.0", "controller.x.kp: unknown key"),
    ("[noise]", "[noize]", "noise: missing section"),
    ("duration_s = 60.0", "duration_s = 60.0\n[scenario.circles]",
     "scenario.circles: unknown section (did you mean circle?)"),
])
def test_bad_values_name_file_field_value_and_rule(old, new, expected):
    problems = _problems(GOOD.replace(old, new, 1))
    assert any(line.startswith(f"presets/x.toml: {expected}") for line in problems), problems


def test_every_gain_of_both_axes_is_required():
    text = GOOD.replace("b2 = 10.0\n", "", 1)
    assert _problems(text) == ["presets/x.toml: controller.x.b2: missing"]
    problems = _problems(GOOD.replace("[controller.y]", "[other]"))
    assert "presets/x.toml: controller.y: missing section" in problems


def test_invalid_toml_and_unreadable_file(tmp_path):
    assert _problems("a = [")[0].startswith("presets/x.toml: invalid TOML: ")
    with pytest.raises(presets.PresetError, match="cannot read"):
        presets.load(tmp_path / "missing.toml")
    (tmp_path / "bin.toml").write_bytes(b"\xff\xfe\x00")
    with pytest.raises(presets.PresetError, match="not UTF-8"):
        presets.load(tmp_path / "bin.toml")


def test_frame_period_must_be_a_multiple_of_dt():
    bad = GOOD.replace("frame_period_s = 0.0", "frame_period_s = 0.0015")
    assert _problems(bad) == ["presets/x.toml: camera.frame_period_s: must be 0 or a whole multiple "
                              "of sim.dt_s (got 0.0015 with dt_s = 0.001)"]


def test_overrides_are_validated_like_the_file():
    p = presets.loads(GOOD, overrides={"controller.x.k0": 80.0, "camera.euler_deg.0": 85.0,
                                       "scenario.steps.reach_px": 5.0})
    assert p.controller.x.k0 == 80.0 and p.camera.euler_deg[0] == 85.0
    assert p.scenario.steps.reach_px == 5.0
    assert _problems(GOOD, overrides={"controller.x.delta": -2.0}) == [
        "presets/x.toml: controller.x.delta: must be > 0 (got -2.0)"]
    assert _problems(GOOD, overrides={"controller.z.k0": 1.0}) == [
        "presets/x.toml: controller.z: unknown section"]
    assert "index out of range" in _problems(GOOD, overrides={"camera.euler_deg.5": 1.0})[0]


def test_parse_set_args():
    assert presets.parse_set_args(["a.b=1e-3", "c=true", "d=[1, 2]", "e=steps"]) == {
        "a.b": 1e-3, "c": True, "d": [1, 2], "e": "steps"}
    with pytest.raises(presets.PresetError, match="KEY=VALUE"):
        presets.parse_set_args(["novalue"])


def test_save_is_atomic(tmp_path, monkeypatch):
    path = tmp_path / "mine.toml"
    presets.save(Preset(), path)
    before = path.read_bytes()

    def broken_replace(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", broken_replace)
    changed = Preset.model_validate({**presets.to_dict(Preset()), "noise": {"seed": 5}})
    with pytest.raises(OSError):
        presets.save(changed, path)
    assert path.read_bytes() == before  # the old file is whole
    assert [p.name for p in tmp_path.iterdir()] == ["mine.toml"]  # no temporary left behind


@pytest.mark.parametrize("name", ["../evil", "/etc/passwd", "a/b", ".hidden", "", "x" * 65,
                                  "bad name", "..", "c:\\x", "ok\x00.toml"])
def test_unsafe_names_are_refused(tmp_path, name):
    with pytest.raises(presets.PresetError):
        presets.safe_preset_path(tmp_path, name)


def test_safe_names_stay_in_the_folder(tmp_path):
    assert presets.safe_preset_path(tmp_path, "my-gains_2.toml") == (tmp_path / "my-gains_2.toml").resolve()
    assert presets.safe_preset_path(tmp_path, "v1.2") == (tmp_path / "v1.2.toml").resolve()


def test_resolve_paths_names_and_builtins(tmp_path):
    presets.save(presets.load_builtin("paper-experiment"), tmp_path / "mine.toml")
    assert presets.resolve("mine", tmp_path)[0] == str(tmp_path / "mine.toml")
    assert presets.resolve(str(tmp_path / "mine.toml"))[1] == presets.load_builtin("paper-experiment")
    assert presets.resolve("paper-simulation")[0] == "builtin:paper-simulation"
    with pytest.raises(presets.PresetError, match="unknown preset"):
        presets.resolve("no-such-preset", tmp_path)


def test_fixed_key_names_exist_in_shipped_presets():
    data = tomllib.loads(GOOD)
    assert set(data["controller"]["x"]) == set(GAIN_NAMES) == set(data["controller"]["y"])
    assert len(GAIN_NAMES) == 13
    for section, key in [("noise", "sigma_px"), ("noise", "seed"), ("sim", "dt_s"),
                         ("scenario", "duration_s")]:
        assert key in data[section]


def test_default_model_is_the_paper_simulation_preset():
    shipped = presets.load_builtin("paper-simulation")
    assert shipped.model_copy(update={"meta": Preset().meta, "expect": Preset().expect}) == Preset()
