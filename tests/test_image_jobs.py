"""Image mode's jobs: sized by one rule (handeye_core.limits) before anything runs, and a marker
that can never be detected refused in one line, exit 2, before any run.

The rule's figures come from benchmarks/bench_image_mode.py; what is tested is what a rule must
do whatever its constants: projection mode costs nothing more, an image frame more than a step,
a larger, blurred or noisy marker more, and the command line, the sweep, the study and the tune
all count the same way (the dashboard's panels call the same core checks).
"""

from __future__ import annotations

import pytest

from app.cli import main
from handeye_core.errors import PresetError
from handeye_core.limits import image_frame_steps, run_steps, weighted_steps
from handeye_core.presets import load_builtin
from handeye_core.study import StudySpec, spec_from
from handeye_core.sweep import check_sweep_size, parse_grid, sweep_steps

IMAGE = {"camera.measure": "image"}


def test_image_frames_weigh_more_and_grow_with_the_marker():
    proj, img = load_builtin("paper-simulation"), load_builtin("paper-simulation", IMAGE)
    assert image_frame_steps(proj) == 0 and weighted_steps(proj, 1000) == 1000
    base = image_frame_steps(img)
    assert base >= 1 and weighted_steps(img, 1000) == 1000 + 1000 * base
    bigger = image_frame_steps(load_builtin("paper-simulation", {**IMAGE, "marker.size_mm": 120}))
    blurred = image_frame_steps(load_builtin("paper-simulation", {**IMAGE, "marker.blur_px": 2}))
    noisy = image_frame_steps(load_builtin("paper-simulation",
                                           {**IMAGE, "marker.sensor_noise_dn": 4}))
    assert bigger > base and blurred > base and noisy > base
    # a frame every 10 steps: a tenth of the frames
    slow = load_builtin("paper-simulation", {**IMAGE, "camera.frame_period_s": 0.01})
    assert weighted_steps(slow, 1000) == 1000 + 100 * image_frame_steps(slow)


def test_the_sweep_and_the_study_count_image_frames_by_the_same_rule():
    img = load_builtin("paper-simulation", IMAGE)
    proj = load_builtin("paper-simulation")
    axes = [parse_grid("controller.x.k0=40:60:3")]
    per_run = run_steps(img.scenario.duration_s, img.sim.dt_s)
    assert sweep_steps(proj, axes, 1) == 3 * per_run
    assert sweep_steps(img, axes, 1) == weighted_steps(img, 3 * per_run)
    # a limit the projection sweep fits in refuses the image one, naming image mode
    limit = 3 * per_run
    check_sweep_size(proj, axes, 1, max_steps=limit)
    with pytest.raises(PresetError) as err:
        check_sweep_size(img, axes, 1, max_steps=limit)
    assert "image mode" in err.value.problems[0]
    spec = spec_from([("paper-simulation", img)], "-20:20:3", "0:0:1", None, 1, 20.0)
    assert isinstance(spec, StudySpec)
    assert spec.steps() == weighted_steps(img, 3 * run_steps(20.0, img.sim.dt_s))


def test_the_command_line_refuses_a_run_by_the_weighted_count(capsys):
    img = load_builtin("paper-simulation", IMAGE)
    steps = run_steps(img.scenario.duration_s, img.sim.dt_s)
    argv = ["run", "paper-simulation", "--set", "camera.measure=image",
            "--max-steps", str(steps + 1)]
    assert main(argv) == 2
    out = capsys.readouterr()
    line = (out.err or out.out).strip()
    assert len(line.splitlines()) == 1 and "image mode" in line
    assert f"{weighted_steps(img, steps):.3g}" in line


@pytest.mark.parametrize("sets, words", [
    (["marker.level=30"], "level and background must differ"),
    (["marker.size_mm=0"], "marker.size_mm: must be > 0"),
    (["marker.blur_px=20", "camera.image_size_px=[160, 120]"], "larger than the 160 x 120 px"),
    (["marker.min_area_px=1e9"], "no blob could be detected"),
])
@pytest.mark.parametrize("job", [
    ["run", "paper-simulation"],
    ["study", "robustness", "paper-simulation", "--out", "{tmp}"],
    ["tune", "paper-simulation", "--over-poses", "--out", "{tmp}/t.toml"],
], ids=["run", "study", "robust-tune"])
def test_a_marker_never_detected_is_one_line_and_exit_2(sets, words, job, tmp_path, capsys):
    argv = [a.replace("{tmp}", str(tmp_path)) for a in job]
    for s in ["camera.measure=image", *sets]:
        argv += ["--set", s]
    assert main(argv) == 2
    out = capsys.readouterr()
    text = (out.err + out.out).strip()
    assert len(text.splitlines()) == 1 and words in text
    assert not list(tmp_path.iterdir())  # nothing ran, nothing written


def test_projection_mode_ignores_the_markers_image_rules():
    p = load_builtin("paper-simulation", {"marker.blur_px": 20.0,
                                          "camera.image_size_px": [160, 120]})
    assert p.camera.measure == "projection"
