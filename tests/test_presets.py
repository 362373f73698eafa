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


# -- unknown keys, booleans, bounded output ------------------------------------------------------

@pytest.mark.parametrize("old,new,expected", [
    ("k0 = 60.0", "kO = 60.0", "controller.x.kO: unknown key (did you mean k0?)"),
    ("[noise]", "[nosie]", "nosie: unknown section (did you mean noise?)"),
    ("sigma_px =", "sigmapx =", "noise.sigmapx: unknown key (did you mean sigma_px?)"),
    ("[camera]", "[camera]\nfocal = 1.0", "camera.focal: unknown key (did you mean focal_mm?)"),
    ("[controller.y]", "[controler.y]", "controler: unknown section (did you mean controller?)"),
    ("[sim]", "[sim]\nzzzz = 1", "sim.zzzz: unknown key"),
])
def test_an_unknown_key_is_named_with_the_closest_known_name(old, new, expected):
    problems = _problems(GOOD.replace(old, new, 1))
    assert f"presets/x.toml: {expected}" in problems, problems


def test_unknown_keys_are_named_in_overrides_and_steps_waypoints_too():
    assert _problems(GOOD, overrides={"controller.x.kO": 60.0}) == [
        "presets/x.toml: controller.x.kO: unknown key (did you mean k0?)"]
    waypoints = '\n[[scenario.steps.waypoints]]\nt_s = 0.0\nx_px = 1.0\ny_px = 2.0\nxpx = 3.0\n'
    text = GOOD.replace("[noise]", waypoints + "\n[noise]", 1)
    assert ("presets/x.toml: scenario.steps.waypoints.0.xpx: unknown key (did you mean x_px?)"
            in _problems(text))


def test_suggestions_come_from_the_models_field_names():
    # Every field of every section is a known name: no false "unknown key" for any of them.
    p = presets.load_builtin("square-arm")
    assert presets.preset_from_dict(presets.to_dict(p)) == p
    assert presets.suggest("kO", GAIN_NAMES) == "k0"
    assert presets.suggest("qqqqqq", GAIN_NAMES) is None


@pytest.mark.parametrize("old,new,key", [
    ("k0 = 60.0", "k0 = true", "controller.x.k0"),
    ("seed = 0", "seed = false", "noise.seed"),
    ("euler_deg = [80.0, -70.0, -160.0]", "euler_deg = [true, -70.0, -160.0]", "camera.euler_deg"),
])
def test_booleans_are_not_numbers(old, new, key):
    assert GOOD.count(old) >= 1
    problems = _problems(GOOD.replace(old, new, 1))
    assert any(line.startswith(f"presets/x.toml: {key}: must be a number, not true or false")
               for line in problems), problems
    assert _problems(GOOD, overrides={"controller.x.k0": True}) == [
        "presets/x.toml: controller.x.k0: must be a number, not true or false (got true)"]


def test_error_output_is_bounded():
    junk = "\n".join(f"junk{i} = {i}" for i in range(500))
    problems = _problems(GOOD.replace("[noise]", f"[noise]\n{junk}", 1))
    assert len(problems) == presets.MAX_PROBLEMS + 1
    assert problems[-1] == f"… and {500 - presets.MAX_PROBLEMS} more"
    long = _problems(GOOD, overrides={"controller.x.k0": list(range(30_000)),
                                      "meta.description": 7})
    assert all(len(line) < 200 for line in long), long
    assert any("controller.x.k0: must be a number (got [0, 1, 2" in line and "…" in line
               for line in long), long
    error = presets.PresetError([f"line {i}" for i in range(1000)])
    assert len(error.problems) == presets.MAX_PROBLEMS + 1 and len(str(error)) < 2000


# -- size, nesting, regular files ------------------------------------------------------------------

def _no_parsing(monkeypatch):
    def refuse(*_a, **_k):
        raise AssertionError("parsed a document that should be refused before parsing")
    monkeypatch.setattr(tomllib, "loads", refuse)


def test_a_file_too_large_is_refused_before_parsing(tmp_path, monkeypatch):
    big = GOOD + "\n# " + "x" * presets.MAX_BYTES + "\n"
    (tmp_path / "big.toml").write_text(big)
    _no_parsing(monkeypatch)
    for call in (lambda: presets.loads(big, "big.toml"),
                 lambda: presets.loads_bytes(big.encode(), "big.toml"),
                 lambda: presets.load(tmp_path / "big.toml")):
        with pytest.raises(presets.PresetError) as info:
            call()
        assert len(info.value.problems) == 1 and "too large for a preset" in info.value.problems[0]


NESTED = {
    "arrays": "a = " + "[" * 5000 + "]" * 5000,
    "inline tables": "a = " + "{b = " * 5000 + "1" + "}" * 5000,
    "table header": "[" + ".".join(["t"] * 5000) + "]\nx = 1\n",
    "dotted key": ".".join(["k"] * 5000) + " = 1\n",
    "arrays of inline tables": "a = " + "[{b = " * 3000 + "1" + "}]" * 3000,
}


@pytest.mark.parametrize("kind", sorted(NESTED))
def test_deep_nesting_is_refused_before_parsing(kind, monkeypatch):
    text = NESTED[kind]
    assert len(text.encode()) < presets.MAX_BYTES
    _no_parsing(monkeypatch)
    with pytest.raises(presets.PresetError) as info:
        presets.loads(text, "deep.toml")
    assert info.value.problems == [f"deep.toml: nested too deeply for a preset (more than "
                                   f"{presets.MAX_NESTING} levels of tables, keys and arrays)"]


def test_nesting_depth_bounds_the_parsed_depth_and_fits_every_shipped_preset():
    for name in presets.builtin_names():
        text = presets.builtin_text(name)
        assert presets.data_depth(tomllib.loads(text)) <= presets.nesting_depth(text) <= 12
    for text in ('a = "[[[[{{{{"  # ]]]] [[[\nb = 1', "s = '''\n[[[[\n'''", 'x = """a\\"""[["""'):
        assert presets.nesting_depth(text) == 1  # brackets in strings and comments do not count
    # A dict built by a program (not TOML text) is bounded too, without recursion.
    deep: dict = {}
    node = deep
    for _ in range(5000):
        node["a"] = {}
        node = node["a"]
    with pytest.raises(presets.PresetError, match="nested too deeply"):
        presets.preset_from_dict(deep)


def test_only_regular_files_are_read_and_nothing_blocks(tmp_path):
    import threading

    fifo, folder = tmp_path / "x.toml", tmp_path / "paper-simulation.toml"
    os.mkfifo(fifo)
    folder.mkdir()
    results: dict[str, str] = {}

    def attempt(label, path):
        try:
            presets.load(path)
        except presets.PresetError as exc:
            results[label] = exc.problems[0]

    threads = [threading.Thread(target=attempt, args=a, daemon=True)
               for a in [("fifo", fifo), ("dir", folder), ("device", "/dev/zero")]]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=10)
    assert results == {"fifo": f"{fifo}: cannot read: a FIFO, not a preset file",
                       "dir": f"{folder}: cannot read: a directory, not a preset file",
                       "device": "/dev/zero: cannot read: a device, not a preset file"}
    # A directory named like a built-in in the presets folder does not shadow it.
    assert presets.resolve("paper-simulation", tmp_path)[0] == "builtin:paper-simulation"
    assert [p.name for p in presets.list_folder(tmp_path)] == ["paper-simulation.toml", "x.toml"]


# -- file modes and temporaries ----------------------------------------------------------------

@pytest.mark.parametrize("umask,mode", [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_a_new_file_gets_0666_less_the_umask(tmp_path, umask, mode):
    old = os.umask(umask)
    try:
        presets.save(Preset(), tmp_path / "new.toml")
    finally:
        os.umask(old)
    assert (tmp_path / "new.toml").stat().st_mode & 0o777 == mode


def test_overwriting_keeps_the_files_mode(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text("old")
    for mode in (0o640, 0o644, 0o600):
        path.chmod(mode)
        presets.save(Preset(), path)
        assert path.stat().st_mode & 0o777 == mode
    assert presets.load(path) == Preset()


def test_a_write_error_names_the_users_path_not_the_temporary(tmp_path):
    target = tmp_path / "nope" / "s.toml"
    with pytest.raises(OSError) as info:
        presets.atomic_write_text(target, "x")
    assert info.value.filename == str(target) and ".tmp" not in str(info.value)
    (tmp_path / "adir.toml").mkdir()
    with pytest.raises(OSError) as info:
        presets.atomic_write_text(tmp_path / "adir.toml", "x")
    assert info.value.filename == str(tmp_path / "adir.toml")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["adir.toml"]  # no temporary left


def test_stale_temporaries_of_our_naming_are_removed(tmp_path):
    stale = tmp_path / ".same.toml.kcy9ecja.tmp"  # a killed save's temporary file
    fresh = tmp_path / ".other.toml.0a1b2c3d.tmp"
    foreign = tmp_path / ".notes.tmp"
    for p in (stale, fresh, foreign):
        p.write_text("partial")
    os.utime(stale, (0, 1_000_000))
    os.utime(foreign, (0, 1_000_000))
    assert presets.remove_stale_temporaries(tmp_path) == [stale]
    assert sorted(p.name for p in tmp_path.iterdir()) == [".notes.tmp", ".other.toml.0a1b2c3d.tmp"]


def test_the_expect_comment_is_written_above_expect_and_round_trips(tmp_path):
    p = presets.load_builtin("paper-simulation")
    text = presets.dumps(p, "measured on save\nsecond line")
    assert "# measured on save\n# second line\n[expect]\n" in text
    assert presets.loads(text) == p


def test_atomic_writer_streams_and_an_error_keeps_the_old_file(tmp_path):
    path = tmp_path / "rows.csv"
    with presets.atomic_writer(path) as handle:
        for i in range(3):
            handle.write(f"{i}\n")
    assert path.read_text() == "0\n1\n2\n"
    path.chmod(0o640)
    with pytest.raises(RuntimeError):
        with presets.atomic_writer(path, binary=True) as handle:
            handle.write(b"half")
            raise RuntimeError("interrupted")
    assert path.read_text() == "0\n1\n2\n" and [p.name for p in tmp_path.iterdir()] == ["rows.csv"]
    with presets.atomic_writer(path, binary=True) as handle:
        handle.write(b"new")
    assert path.read_bytes() == b"new" and path.stat().st_mode & 0o777 == 0o640


def test_every_model_field_is_resolved_without_building_a_preset_first():
    """The dashboard generates controls from model_fields: a forward reference left there (a
    table naming a model defined below it) broke `serve --preset file.toml`."""
    import typing

    from handeye_core import params

    for model in vars(params).values():
        if isinstance(model, type) and issubclass(model, params.Section):
            for name, info in model.model_fields.items():
                assert not isinstance(info.annotation, typing.ForwardRef), (model, name)
