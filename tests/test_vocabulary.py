"""The core's typed vocabulary: scenario kinds from one table (an unknown kind is an error), one
run status shared by the compiled loops and the records, one count of a run's steps, one job-size
rule for the command line and the dashboard, and problems each caller words for itself."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from app.cli.main import main
from app.cli.problems import cli_line
from app.gui.panels import robustness as robustness_panel
from app.gui.problems import gui_line
from handeye_core import frame_loop, kernel, members, mujoco_loop, params, scenario_kinds, sim
from handeye_core.errors import PresetError, Problem
from handeye_core.limits import image_frame_steps, run_steps, weighted_steps
from handeye_core.margins import MarginSpec, plan
from handeye_core.presets import load_builtin, to_dict
from handeye_core.robust import pose_grid
from handeye_core.scenarios import pack, scenario_floats
from handeye_core.status import RunStatus

ROOT = Path(__file__).resolve().parent.parent
IMAGE = {"camera.measure": "image"}


# -- scenario kinds ------------------------------------------------------------------------------
def test_an_unknown_scenario_kind_is_an_error_not_a_step_task():
    with pytest.raises(ValueError, match="unknown kind 'spiral'.*circle, steps"):
        scenario_kinds.facts("spiral")
    unknown = params.ScenarioParams.model_construct(**{
        **params.ScenarioParams().model_dump(), "kind": "spiral"})  # past the schema's check
    with pytest.raises(ValueError, match="spiral"):
        scenario_floats(unknown)
    with pytest.raises(PresetError, match="scenario.kind"):
        load_builtin("paper-simulation", {"scenario.kind": "spiral"})


def test_the_facts_of_a_kind_are_what_its_table_has():
    """A kind has waypoints (sampled by the view rule, drawn in Fig. 5) exactly when its model has
    a waypoints field, and may stop on reaching exactly when it has a reach_px field."""
    for kind in scenario_kinds.KINDS:
        fields = params.scenario_model(kind).model_fields
        f = scenario_kinds.facts(kind)
        assert f.waypoints == ("waypoints" in fields), kind
        assert f.reaches == ("reach_px" in fields), kind
        assert getattr(kernel, f"SCEN_{kind.upper()}") == f.scen_id


def test_only_a_kind_that_reaches_packs_its_reach():
    import numpy as np

    for kind in scenario_kinds.KINDS:
        sc = params.ScenarioParams(kind=kind, steps={"reach_px": 3.0, "waypoints": [
            {"t_s": 0.0, "x_px": 1.0, "y_px": 2.0}]})
        pf, pi = np.zeros(kernel.N_PF), np.zeros(kernel.N_PI, dtype=np.int64)
        pack(sc, pf, pi, np.zeros((1, 3)))
        assert pf[kernel.PF_REACH] == (3.0 if kind == "steps" else 0.0)
        assert pi[kernel.PI_SCEN] == scenario_kinds.facts(kind).scen_id


# -- run status ----------------------------------------------------------------------------------
def test_the_run_status_is_one_enum_the_compiled_loops_hold_as_ints():
    assert [(s.name, int(s)) for s in RunStatus] == [
        ("RUNNING", 0), ("FINISHED", 1), ("REACHED", 2), ("DIVERGED", 3), ("LOST", 4)]
    for s in RunStatus:
        assert getattr(kernel, s.name) == int(s) and type(getattr(kernel, s.name)) is int
        assert members.STATUS[int(s)] == s.word == getattr(sim, s.name)
        assert RunStatus.of(s.word) is s
    assert frame_loop.LOST == mujoco_loop.LOST == RunStatus.LOST
    with pytest.raises(ValueError, match="not a run status"):
        RunStatus.of("paused")


def test_a_diverging_run_reads_its_status_code_as_the_word():
    from handeye_core.sim import Simulation

    # a Jacobian estimate of the wrong sign pushes the hand away: the run must diverge
    p = load_builtin("paper-simulation", {"controller.x.j_hat": -0.9, "controller.y.j_hat": -0.9})
    sim_ = Simulation(p, record=False)
    r = sim_.run()
    assert r.metrics.status == RunStatus.DIVERGED.word and r.metrics.diverged
    assert RunStatus(int(sim_._m.s[0, kernel.S_STATUS])) is RunStatus.DIVERGED  # the code


# -- one run_steps ---------------------------------------------------------------------------------
def test_one_run_steps_in_the_code():
    defs = [str(p.relative_to(ROOT)) for top in ("handeye_core", "app")
            for p in (ROOT / top).rglob("*.py") if re.search(r"^def run_steps\(", p.read_text(),
                                                               re.M)]
    assert defs == ["handeye_core/limits.py"]
    assert run_steps(60.0, 0.001) == 60_000  # 60 s / 1 ms, whatever the float round-off
    assert run_steps(0.0105, 0.001) == 11  # a part step is a whole step
    assert run_steps(1.0, 0.0) == 10**18  # no step: refused by every size limit


def test_chunks_are_sized_by_the_same_count():
    from handeye_core.execution import base_run_steps

    p = load_builtin("paper-simulation", {"scenario.duration_s": 12.3, "sim.dt_s": 0.0007})
    assert base_run_steps(to_dict(p)) == run_steps(12.3, 0.0007) == 17_572  # ceil(17571.43)
    assert base_run_steps({}) == 60_000  # a base that does not say: the default's 60 s at 1 ms


# -- one job-size rule --------------------------------------------------------------------------
def test_the_margins_of_an_image_preset_are_sized_by_the_weighted_rule():
    img = load_builtin("paper-simulation", IMAGE)
    runs, steps = plan(img, MarginSpec())
    raw = runs * run_steps(img.scenario.duration_s, img.sim.dt_s)
    assert image_frame_steps(img) > 0 and steps == weighted_steps(img, raw) > raw


def test_the_live_map_is_sized_by_the_weighted_rule():
    img = load_builtin("paper-simulation", IMAGE)
    g = pose_grid(img, "-20:20:3", "0:0:1", None, 1, 15.0, 400)
    raw = len(g.poses) * run_steps(15.0, img.sim.dt_s)
    assert g.steps() == weighted_steps(img, raw) > raw


def test_the_command_line_and_the_dashboard_size_the_same_margins_job_the_same(dash, capsys):
    img = load_builtin("paper-simulation", IMAGE)
    m = dash.margins
    m.steady.value = 200.0
    with pytest.raises(PresetError) as refused:
        m.job(img)
    gui = refused.value.problems[0]
    runs, gui_steps = re.search(r"a search of (\d+) runs .* is (\S+) integration steps",
                                gui).groups()
    length = img.metrics.settle_s + 200.0
    assert main(["margins", "paper-simulation", "--set", "camera.measure=image", "--set",
                 f"scenario.duration_s={length:g}", "--max-steps", "1"]) == 2
    cli = capsys.readouterr().err.strip()
    assert len(cli.splitlines()) == 1 and "image mode" in cli, cli
    assert f"({runs} runs at most)" in cli
    assert re.search(r": (\S+) integration steps", cli).group(1) == gui_steps
    raw = int(runs) * run_steps(length, img.sim.dt_s)
    assert gui_steps == f"{weighted_steps(img, raw):.3g}" != f"{raw:.3g}"


# -- problems ------------------------------------------------------------------------------------
def test_a_problem_names_its_field_and_each_caller_words_it():
    p = Problem("yaw", "-40:40:0", "A, B and B - A must be finite", "--yaw")
    assert str(p) == "yaw -40:40:0: A, B and B - A must be finite"  # the core's: no flag
    assert cli_line(p) == "--yaw -40:40:0: A, B and B - A must be finite"
    assert gui_line(p, {"yaw": "Map yaw deg"}) == "Map yaw deg -40:40:0: A, B and B - A must be finite"
    big = Problem("poses", "", "too many runs", "--over-poses", allow="--max-runs")
    assert cli_line(big) == "--over-poses: too many runs, or pass --max-runs N"
    assert gui_line(big, {"poses": "Robustness map"}, "use the study folder") == \
        "Robustness map: too many runs, or use the study folder"
    assert cli_line("a line already") == gui_line("a line already", {}) == "a line already"



def _refusals() -> list[tuple[str, PresetError]]:
    """(flag, the refusal) of each job argument the core checks that is not a preset key."""
    from handeye_core import certificate, export, frequency, robust, sweep, tune

    paper = load_builtin("paper-simulation")
    calls = [
        ("--freqs", lambda: frequency.parse_freqs("1:2")),
        ("--freqs", lambda: frequency.parse_freqs("3:1:2")),
        ("--input", lambda: frequency.check_request(
            paper, frequency.BodeRequest("torque", freqs_hz=(1.0,)), "p")),
        ("--axis", lambda: frequency.check_request(
            paper, frequency.BodeRequest(axis="z", freqs_hz=(1.0,)), "p")),
        ("--optimiser", lambda: robust.robust_tune(paper, pose_grid(paper, "0:0:1", "0:0:1"),
                                                   ["controller.*.k0"], [1], optimiser="sgd")),
        ("--lang", lambda: export.export(paper, "rust")),
        ("--certificate-e-px", lambda: certificate.check_e(float("nan"))),
        ("--range", lambda: tune.parse_ranges(["controller.*.k0=1"])),
        ("--range", lambda: tune.dims_for(["controller.*.k0"], {"controller.*.r": (1.0, 2.0)})),
        ("--range", lambda: tune.dims_for(["controller.*.k0"], {"controller.*.k0": (5.0, 1.0)})),
        ("--grid", lambda: sweep.parse_grid("controller.*.k0=log:0:5:3")),
        ("--grid", lambda: sweep.check_sweep(paper, [sweep.parse_grid("noise.seed=0:3:4")],
                                             [0, 1])),
        ("--duration", lambda: tune.check_tune(paper, 5.0)),  # no steady window
    ]
    out = []
    for flag, call in calls:
        with pytest.raises(PresetError) as refused:
            call()
        out.append((flag, refused.value))
    return out


def test_a_job_argument_is_refused_in_the_cores_words_and_the_command_line_names_its_flag():
    """The refusals of the parsers of job arguments (Bode frequencies and input, the robust
    tune's optimiser, the export's language, the certificate's E, tune ranges) are Problems: the
    core's own line names the field, never a flag; the command line's names the flag."""
    for flag, exc in _refusals():
        (found,) = exc.found
        assert isinstance(found, Problem) and found.flag == flag, found
        assert "--" not in exc.problems[0], exc.problems[0]
        assert flag in cli_line(found) and "--" not in found.rule, cli_line(found)



def test_the_sweep_and_tune_panels_name_their_own_controls(dash):
    """The same refusals in the dashboard: its controls' labels, never a flag."""
    s = dash.sweep
    s.key1.value, s.key2.value = "controller.*.k0", "controller.*.k0"
    s.metric.value, s.run_length.value = "steady RMS px (worse axis)", 5.0
    with pytest.raises(PresetError) as refused:
        s.request()
    twice, window = refused.value.problems
    assert twice.startswith("Key 1 (rows), Key 2 (columns) controller.*.k0, controller.*.k0: a "
                            "key is given twice"), twice
    assert "Run length s: runs of 5 s end before metrics.settle_s = 10 s" in window, window
    s.key2.value = "controller.*.r"
    s.start1.value = -1.0  # k0 is log-spaced: START must be > 0
    with pytest.raises(PresetError) as refused:
        s.request()
    assert refused.value.problems[0].startswith("Sweep axis controller.*.k0=log:-1"), \
        refused.value.problems
    t = dash.tune
    t.run_length.value = 5.0
    with pytest.raises(PresetError) as refused:
        t.request()
    (line,) = refused.value.problems
    assert line.startswith("Tune run length s: runs of 5 s end before") and "--" not in line


def test_a_refusal_in_a_worker_process_reaches_the_dashboard_as_its_problems():
    """A job's child process (app/runtime/processes.py) sends a refusal's Problems back, so the
    panel words it with its own controls (the robust tune's budget: "Budget s", not --budget-s)."""
    from app.gui.problems import gui_lines
    from app.runtime.processes import run_in_process

    with pytest.raises(PresetError) as refused:
        run_in_process(_refuse_budget, (), on_progress=lambda _p: None,
                       stop_requested=lambda: False)
    (found,) = refused.value.found
    assert isinstance(found, Problem) and found.field == "budget_s"
    (line,) = gui_lines(refused.value, {"budget_s": "Budget s"})
    assert line.startswith("robust tune: Budget s 2: ended before") and "--" not in line, line


def _refuse_budget(report, should_stop) -> None:
    """(in a child) A refusal as the robust tune's budget gives it."""
    raise PresetError([Problem("budget_s", "2", "ended before the base preset was evaluated on "
                               "the grid: raise it", "--budget-s", source="robust tune")])


def test_a_job_over_a_size_limit_is_a_problem_of_the_job_each_caller_words():
    from handeye_core.limits import check_runs, check_steps

    with pytest.raises(PresetError) as runs:
        check_runs("study", 30_000, 20_000)
    with pytest.raises(PresetError) as steps:
        check_steps("sweep", 6 * 10**10, 1e10, 6e5)
    (r,), (s,) = runs.value.found, steps.value.found
    assert str(r) == "study: 3e+04 runs exceed the limit of 2e+04"  # the core's: no flag
    assert cli_line(r) == ("study: 3e+04 runs exceed the limit of 2e+04; raise it with "
                           "--max-runs 30000 if you mean it")
    assert gui_line(r, {"study": "Robustness study"}, "use fewer Study seeds") == \
        "Robustness study: 3e+04 runs exceed the limit of 2e+04; use fewer Study seeds"
    # 6e10 steps at 6e5 steps/s are 1e5 s, 27.8 h
    assert cli_line(s) == ("sweep: 6e+10 integration steps (about 27.8 h on this machine) "
                           "exceed the limit of 1e+10; raise it with --max-steps 60000000000 if "
                           "you mean it")


def test_a_study_too_large_names_the_flag_on_the_command_line_and_the_controls_in_the_dashboard(
        dash, capsys, tmp_path):
    from app.gui.panels.study import MAX_GUI_RUNS

    grid = ["--yaw=-40:40:150", "--pitch=-40:40:150"]  # 22 500 poses
    assert 150 * 150 > MAX_GUI_RUNS
    assert main(["study", "robustness", "paper-simulation", *grid, "--max-runs", "20000",
                 "--out", str(tmp_path / "st")]) == 2
    cli = capsys.readouterr().err.strip()
    assert len(cli.splitlines()) == 1 and "2.25e+04 runs exceed the limit of 2e+04" in cli, cli
    assert cli.endswith("raise it with --max-runs 22500 if you mean it"), cli
    s = dash.study
    s.yaw.value, s.pitch.value = "-40:40:150", "-40:40:150"
    with pytest.raises(PresetError) as refused:
        s.request()
    (gui,) = refused.value.problems
    assert gui.startswith("Robustness study: 2.25e+04 runs exceed the limit of 2e+04"), gui
    assert s.yaw.label in gui and s.seeds.label in gui and "--" not in gui, gui
    assert not (tmp_path / "st").exists()


def test_a_sweep_too_large_names_the_panels_controls_not_a_flag(dash):
    s = dash.sweep
    s.key1.value, s.key2.value = "controller.*.k0", "controller.x.r"
    s.points.value, s.seeds.value, s.run_length.value = 32, 8, 3600.0  # 8192 runs of 3.6e6 steps
    with pytest.raises(PresetError) as refused:
        s.request()
    (gui,) = refused.value.problems
    assert gui.startswith("Sweep (8.19e+03 runs): 2.95e+10 integration steps"), gui
    assert s.points.label in gui and s.run_length.label in gui and "--" not in gui, gui


@pytest.mark.parametrize("yaw, pitch, cli_words, gui_words", [
    ("-40:40:0", "0:0:1", "--yaw -40:40:0: A, B and B - A must be finite",
     "Map yaw deg -40:40:0: A, B and B - A must be finite"),
    ("-200:200:3", "0:0:1", "--yaw -200..200: every angle must be within +-180 deg",
     "Map yaw deg -200..200: every angle must be within +-180 deg"),
    ("-40:40:41", "-40:40:41", "runs per parameter set exceeds the limit of",
     "runs per parameter set exceeds the limit of"),
])
def test_the_same_bad_grid_is_refused_in_each_callers_words(dash, capsys, tmp_path, yaw, pitch,
                                                            cli_words, gui_words):
    out = tmp_path / "t.toml"
    assert main(["tune", "paper-simulation", "--over-poses", "--yaw", yaw, "--pitch", pitch,
                 "--out", str(out)]) == 2
    cli = capsys.readouterr().err.strip()
    assert len(cli.splitlines()) == 1 and cli_words in cli and "Map " not in cli, cli
    r = dash.robustness
    r.yaw.value, r.pitch.value = yaw, pitch
    with pytest.raises(PresetError) as refused:
        r.grid()
    (gui,) = refused.value.problems
    assert gui_words in gui and "--" not in gui, gui
    if "exceeds" in gui:
        assert cli.endswith("or pass --max-runs N") and gui.startswith("Robustness map: ")
        assert gui.endswith("or use the Robustness study folder")
    assert not out.exists()
    assert robustness_panel.CONTROLS["yaw"] == r.yaw.label


# -- one constant each ---------------------------------------------------------------------------
def test_in_front_of_the_camera_is_one_threshold():
    from handeye_core.camera import IN_FRONT_MM

    literal = re.compile(r"\b(z|zc|qz|depth|c\[2\]|rim\[:, 2\])\)? > (1e-6|1\.0e-6|0\.0)\b")
    found = [f"{p.relative_to(ROOT)}:{i}" for p in (ROOT / "handeye_core").rglob("*.py")
             for i, line in enumerate(p.read_text().splitlines(), 1) if literal.search(line)]
    assert found == [] and IN_FRONT_MM == 1e-6


def test_the_ur5_dh_table_is_written_once():
    """The kernel's DH constants are arm.py's published table (UR's values, standard DH), with
    cos(pi/2) exactly 0; the MuJoCo model is generated from the same arrays (ur5_mjcf.py)."""
    import math

    from handeye_core import arm

    assert kernel._DH_A == (0.0, -0.425, -0.39225, 0.0, 0.0, 0.0) == tuple(arm.UR5_A_M)
    assert kernel._DH_D == (0.089159, 0.0, 0.0, 0.10915, 0.09465, 0.0823) == tuple(arm.UR5_D_M)
    alpha = (math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0)
    assert kernel._DH_CA == tuple(0.0 if abs(math.cos(a)) < 1e-12 else math.cos(a) for a in alpha)
    assert kernel._DH_SA == tuple(math.sin(a) for a in alpha)
    source = (ROOT / "handeye_core" / "kernel.py").read_text()
    assert "0.39225" not in source and "0.089159" not in source  # no copy by hand


# -- command and message kinds -------------------------------------------------------------------
def test_the_mailbox_takes_a_pin_request_of_its_enum_only():
    from app.runtime.mailbox import Mailbox, Pin

    box = Mailbox()
    box.pin(Pin.UNPIN)
    assert box.take().pin is Pin.UNPIN and box.take().pin is None
    box.apply_and_restart()  # nothing pinned yet asked: pin if none is
    assert box.take().pin is Pin.PIN_IF_NONE
    box.pin(Pin.PIN)
    box.apply_and_restart()  # an explicit pin is kept
    assert box.take().pin is Pin.PIN
    with pytest.raises(ValueError):
        box.pin("pin-if-you-like")


def test_the_rig_processes_messages_are_enums_that_cross_a_pipe():
    import multiprocessing as mp

    from app.rig.proc import FromLoop, ToLoop

    assert len({*ToLoop, *FromLoop}) == len(ToLoop) + len(FromLoop)  # no kind means two things
    ours, theirs = mp.get_context("spawn").Pipe()
    for msg in ((ToLoop.ARM, 3, 7), (FromLoop.REPLY, 7, ""), (ToLoop.QUIT,)):
        ours.send(msg)
        got = theirs.recv()
        assert got == msg and type(got[0]) is type(msg[0])  # the member itself, not a bare str
    ours.close(), theirs.close()
