"""The law table (laws.py) is the one answer to every law fact, and the kinds come from one list.

The facts are checked against what they describe, independently: the pydantic models of
params.py (which table holds a law's parameters, whether it has a calibration camera, the ADRC
axis gains) and the compiled registry built from them. Every job that needs a fact asks it, with
one message, on the command line and in the core alike.
"""

from __future__ import annotations

import dataclasses
import typing

import pytest

from handeye_core import laws, params
from handeye_core.errors import PresetError
from handeye_core.presets import load_builtin
from handeye_core.sweep import check_sweep, expand_key, parse_grid
from handeye_core.tune import check_tune


def _model_at(table: str) -> type:
    model: type = params.Preset
    for part in table.split("."):
        model = model.model_fields[part].annotation
    return model


@pytest.mark.parametrize("law", laws.LAWS, ids=lambda law: law.kind)
def test_each_law_fact_matches_the_parameter_models(law):
    table = _model_at(law.table)
    if law.table == "controller":  # the ADRC's x and y tables of GAIN_NAMES
        assert law.axis_gains and _model_at("controller.x") is params.AxisGains
    else:
        assert not law.axis_gains and law.table == f"controller.{law.kind}"
    assert law.calibration == ("calibration" in table.model_fields)
    assert law.requires_gains == law.axis_gains  # a preset must spell out the gains it reads
    for key in law.tune:  # what tune varies is the law's own, each with a ui range to search
        assert laws.owner(key) == law.kind
        for one in expand_key(key):
            model, name = _model_at(one.rsplit(".", 1)[0]), one.rsplit(".", 1)[1]
            assert "ui" in (model.model_fields[name].json_schema_extra or {}), one
    for name in law.jacobian:  # its Jacobian estimate is a field of its table, in px/mm
        *path, leaf = f"{law.table}.{name}".split(".")
        assert _model_at(".".join(path)).model_fields[leaf].json_schema_extra["unit"] == "px/mm"
    # its observer's input gain, one per image axis (x then y), is a px/mm field of its table
    assert len(law.observer_gain) in (0, 2)
    for name, axis in zip(law.observer_gain, "xy"):
        *path, leaf = f"{law.table}.{name}".split(".")
        assert path[-1] == axis
        assert _model_at(".".join(path)).model_fields[leaf].json_schema_extra["unit"] == "px/mm"


def test_every_law_of_the_registry_is_a_module_of_laws_with_all_its_parts():
    """A law is its module in laws/ and nothing else: its facts, model, state and trace names,
    pack and compiled reset / update, and its C template (or None) are that module's, and no
    law lives anywhere else (controllers/ holds only the registry)."""
    from pathlib import Path

    from handeye_core.controllers import CONTROLLERS, N_PARAMS, N_STATE, law_module
    from handeye_core.jit import Dispatcher
    from handeye_core.lawkit import KERNEL_MARK, CTemplate, LawFacts
    from handeye_core.section import Section

    folder = Path(laws.__file__).parent
    files = sorted(p.stem for p in folder.glob("*.py") if not p.name.startswith("_"))
    assert sorted(CONTROLLERS) == sorted(laws.MODULES) == files
    assert [p.name for p in (folder.parent / "controllers").glob("*.py")] == ["__init__.py"]
    paper = load_builtin("paper-simulation")
    for kind, law in CONTROLLERS.items():
        module = law_module(kind)
        assert Path(module.__file__).parent == folder and module.__name__.endswith("." + kind)
        assert isinstance(module.FACTS, LawFacts) and module.FACTS.kind == kind
        assert laws.FACTS[kind] == dataclasses.replace(module.FACTS, law_id=law.law_id)
        assert issubclass(module.MODEL, Section) and law.model is module.MODEL
        assert law.STATE == module.STATE and len(law.STATE) <= N_STATE
        assert law.TRACE == module.TRACE and len(law.TRACE) == 6
        assert law.pack is module.pack
        assert 0 < len(law.pack(paper.model_copy(update={"controller": paper.controller.model_copy(
            update={"kind": kind})}))) <= N_PARAMS
        for fn in (law.reset, law.update):  # compiled from the module's own marked functions
            assert isinstance(fn, Dispatcher) and hasattr(fn.py_func, KERNEL_MARK)
            assert fn.py_func.__module__ == module.__name__
        assert law.c is module.C and (law.c is None or isinstance(law.c, CTemplate))
        assert (law.c is not None) == law.image_only  # what runs on image positions is exported
    # a marked function a law imports from another (ibvs.feedforward) is that law's one compiled
    # function, not a second compilation of it
    shared = {id(law_module(kind).feedforward) for kind in ("ibvs", "broyden", "ladrc")}
    assert len(shared) == 1 and isinstance(law_module("ladrc").feedforward, Dispatcher)


def test_the_built_in_laws_keep_their_ids_and_the_adrc_is_the_default():
    """The kinds' order (the schema's enum, the dashboard's list, the kernel ids) is the one the
    built-in laws always had; a law added after them does not move it."""
    assert laws.KINDS[:4] == ("adrc", "ibvs", "broyden", "ladrc")
    assert [law.law_id for law in laws.LAWS[:4]] == [0, 1, 2, 3]
    assert params.ControllerParams().kind == "adrc" and laws.AXIS_GAIN_KINDS == ("adrc",)
    assert all(laws.MODULES[law.kind].FACTS.law_id == -1 for law in laws.LAWS[4:])


def test_what_the_jobs_read_of_a_law_comes_from_its_facts():
    """The observer's input gain (metrics), the Jacobian estimate's wording (margins), how the
    observer is stepped (the C export's banner) and what differs on screen (the dashboard's
    editor) are read from the law's module, for every law."""
    from app.runtime.editor import PresetEditor
    from handeye_core.export import export
    from handeye_core.margins import jhat_keys
    from handeye_core.metrics import disturbance_gains

    ladrc = load_builtin("ladrc-circle", overrides={"controller.ladrc.x.b0": 0.7,
                                                    "controller.ladrc.y.b0": -0.4})
    assert disturbance_gains(ladrc.controller) == (0.7, -0.4)
    paper = load_builtin("paper-simulation")
    assert disturbance_gains(paper.controller) == (paper.controller.x.j_hat,
                                                   paper.controller.y.j_hat)
    for kind in ("ibvs", "broyden", "pid"):  # no disturbance observer
        assert disturbance_gains(paper.controller.model_copy(update={"kind": kind})) is None
    broyden = load_builtin("broyden-circle")
    assert jhat_keys(broyden)[1] == ("controller.broyden.j0 (the start of the online "
                                     "estimate)")
    assert jhat_keys(paper)[1] == "controller.x.j_hat and controller.y.j_hat"
    zoh = load_builtin("ladrc-circle", overrides={"controller.ladrc.discretisation": "zoh"})
    assert " exact (zero-order-hold) substep" in export(zoh, "c")["handeye_controller.h"]
    assert " Euler substep" in export(ladrc, "c")["handeye_controller.h"]

    editor = PresetEditor(None, ladrc, "ladrc-circle")  # type: ignore[arg-type]
    editor.preset = load_builtin("ladrc-circle", overrides={
        "controller.ladrc.x.b0": 0.9, "controller.ladrc.y.b0": -0.4,
        "controller.ladrc.discretisation": "zoh",
        "controller.x.k0": 99.0})  # an ADRC gain: not the law the preset runs
    assert editor.gain_differences() == [("ladrc.x.b0", 0.7, 0.9)]
    assert editor.other_differences() == ["controller.x", "controller.ladrc.discretisation"]
    editor = PresetEditor(None, paper, "paper-simulation")  # type: ignore[arg-type]
    editor.preset = load_builtin("paper-simulation", overrides={"controller.y.k0": 61.5})
    assert editor.gain_differences() == [("y.k0", paper.controller.y.k0, 61.5)]
    assert editor.other_differences() == []


def test_the_adrc_tunes_its_13_gains_tied_over_both_axes():
    assert laws.facts("adrc").tune == tuple(f"controller.*.{n}" for n in params.GAIN_NAMES)


def test_the_kinds_come_from_one_list():
    from handeye_core import scenarios
    from handeye_core.controllers import CONTROLLERS

    assert typing.get_args(params.ControllerParams.model_fields["kind"].annotation) == laws.KINDS
    assert params.CONTROLLER_KINDS == laws.KINDS
    assert tuple(CONTROLLERS) == laws.KINDS
    assert [c.law_id for c in CONTROLLERS.values()] == list(range(len(laws.KINDS)))
    for kind, law in CONTROLLERS.items():
        facts = laws.FACTS[kind]
        assert (law.law_id, law.table, law.axis_gains, law.requires_gains, law.calibration) == (
            facts.law_id, facts.table, facts.axis_gains, facts.requires_gains, facts.calibration)
        assert law.model is _model_at(
            "controller.x" if law.table == "controller" else law.table)
    scenario_kinds = typing.get_args(params.ScenarioParams.model_fields["kind"].annotation)
    assert scenario_kinds == params.SCENARIO_KINDS
    assert tuple(scenarios.KINDS) == params.SCENARIO_KINDS
    assert len(set(scenarios.KINDS.values())) == len(params.SCENARIO_KINDS)  # distinct kernel ids
    for kind in params.SCENARIO_KINDS:
        assert params.scenario_model(kind) is params.ScenarioParams.model_fields[kind].annotation
    described = params.ControllerParams.model_fields["kind"].description
    assert all(kind in described for kind in laws.KINDS)


def test_a_tune_of_a_law_without_axis_gains_is_refused_with_the_one_line():
    ibvs = load_builtin("ibvs-circle")
    with pytest.raises(PresetError) as err:
        check_tune(ibvs, 30.0, "builtin:ibvs-circle")
    assert err.value.problems == [laws.tune_refusal("ibvs", "builtin:ibvs-circle")]
    assert "tune needs an ADRC preset" in err.value.problems[0]
    check_tune(load_builtin("paper-simulation"), 30.0)  # the ADRC with a steady window: fine


def test_a_tune_whose_runs_end_before_the_settle_time_is_refused():
    paper = load_builtin("paper-simulation")  # metrics.settle_s = 10
    with pytest.raises(PresetError, match="runs of 5 s end before metrics.settle_s = 10 s"):
        check_tune(paper, 5.0)
    with pytest.raises(PresetError) as err:  # both problems at once, the law first
        check_tune(load_builtin("ibvs-circle"), 5.0)
    assert len(err.value.problems) == 2


def test_a_sweep_of_axis_gains_needs_a_law_that_has_them():
    ibvs = load_builtin("ibvs-circle")
    gains = [parse_grid("controller.*.k0=30:90:3")]
    with pytest.raises(PresetError, match=r"a sweep of controller\.\*\.k0 needs an ADRC preset"):
        check_sweep(ibvs, gains, [0])
    check_sweep(ibvs, [parse_grid("controller.ibvs.gain=1:10:3")], [0])  # its own gain: fine
    check_sweep(load_builtin("ladrc-circle"), [parse_grid("controller.substeps=1:4:4")], [0])
    check_sweep(load_builtin("paper-simulation"), gains, [0, 1])


def test_a_sweep_rule_set_is_checked_whole():
    paper = load_builtin("paper-simulation", overrides={"scenario.duration_s": 8.0})
    axes = [parse_grid("noise.seed=0:3:4"), parse_grid("noise.seed=0:3:4")]
    with pytest.raises(PresetError) as err:
        check_sweep(paper, axes, [0, 1], steady_metric="steady RMS px (worse axis)")
    text = str(err.value)
    assert "a key is given twice" in text and "conflicts with 2 seeds" in text
    assert "runs of 8 s end before metrics.settle_s = 10 s" in text
    check_sweep(paper, axes[:1], [0], steady_metric=None)  # catch-up needs no steady window


def test_the_command_line_sweep_asks_the_registry(tmp_path, capsys):
    """The command-line sweep did not check the law before; it now refuses as the dashboard."""
    from app.cli import main

    rc = main(["sweep", "ibvs-circle", "--grid", "controller.*.k0=30:90:3",
               "--out", str(tmp_path / "s.csv")])
    err = capsys.readouterr().err
    assert rc == 2 and "a sweep of controller.*.k0 needs an ADRC preset" in err
    assert not (tmp_path / "s.csv").exists()


_PROBE = r'''
import importlib.util, sys, pathlib
import handeye_core
core = pathlib.Path(handeye_core.__file__).parent
spec = importlib.util.spec_from_file_location(
    "handeye_core.laws", core / "laws" / "__init__.py",
    submodule_search_locations=[str(core / "laws"), sys.argv[1]])
table = importlib.util.module_from_spec(spec)
sys.modules["handeye_core.laws"] = table
spec.loader.exec_module(table)
from handeye_core import params, presets
from handeye_core.controllers import CONTROLLERS, LawRunner
from handeye_core.export import export, exportable_kinds
from handeye_core.tune import default_keys
p = presets.load_builtin("paper-simulation", overrides={"controller.kind": "probe",
                                                        "controller.probe.x.kp": 3.0,
                                                        "controller.probe.x.kd": 0.0})
law = CONTROLLERS["probe"]
run = LawRunner(p)
run.reset(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1500.0)
u = run.update(10.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1500.0)
c = export(p, "c")
print(law.law_id == len(table.KINDS) - 1, "probe" in params.ControllerParams.model_fields,
      u[0] == (3.0 * 10.0 + p.controller.probe.x.ki * p.frame_dt_s * 10.0) / 0.5,
      "probe" in exportable_kinds(), "HANDEYE_CONTROLLER_KIND \"probe\"" in c["handeye_controller.h"],
      default_keys(p) == tuple(k.replace("pid", "probe") for k in table.facts("pid").tune))
'''


def test_a_law_module_dropped_into_laws_is_a_law_with_nothing_else_edited(tmp_path):
    """The claim of docs/architecture.md ("Adding things"): a copy of laws/pid.py under another
    kind, in a folder the table searches (here beside laws/, in a fresh interpreter), becomes a
    kind, a preset table, a compiled law stepped by LawRunner, a C export and a tune, without
    another file of the package being edited."""
    import subprocess
    import sys
    from pathlib import Path

    core = Path(laws.__file__).parent
    source = (core / "pid.py").read_text(encoding="utf-8")
    probe = source.replace('"pid"', '"probe"').replace("controller.pid", "controller.probe")
    (tmp_path / "probe.py").write_text(probe, encoding="utf-8")
    env = {**__import__("os").environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba")}
    out = subprocess.run([sys.executable, "-c", _PROBE, str(tmp_path)], capture_output=True,
                         text=True, timeout=600, cwd=core.parent.parent, env=env)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.split() == ["True"] * 6, out.stdout
    text = (core.parent.parent / "docs" / "architecture.md").read_text(encoding="utf-8")
    adding = text.split("## Adding things", 1)[1]
    assert "**A control law**: one module, `handeye_core/laws/<kind>.py`" in adding


def test_a_law_module_calls_only_the_compiled_layer_its_compiler_may_import():
    """The placeholders a law module names (lawkit.compiled_name) are bound by controllers/, so
    they must name modules at or below its layer (tests/test_layers.py), as an import there would."""
    import re
    from pathlib import Path

    from tests.test_layers import LAYER_OF

    for kind, module in laws.MODULES.items():
        text = Path(module.__file__).read_text(encoding="utf-8")
        for name in re.findall(r"compiled_name\(\s*\"(\w+)\"", text):
            assert LAYER_OF[name] <= LAYER_OF["controllers"], (kind, name)


def test_no_law_reads_the_feed_flag_itself():
    """The anti-windup's rule (the feed flag lim[5] picks the applied command or the law's own)
    is command.fed, once, and its C twin fed() in export/c_code.py: a law calls it, in its Python
    and in its C template, and never reads the flag."""
    import re
    from pathlib import Path

    import handeye_core.export.c_code as c_code

    for kind, module in laws.MODULES.items():
        text = Path(module.__file__).read_text(encoding="utf-8")
        assert not re.search(r"lim\[5\]", text), kind
    assert "static inline void fed(" in Path(c_code.__file__).read_text(encoding="utf-8")
