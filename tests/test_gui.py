"""Headless tests of the dashboard GUI: controls built from the models, live edits, presets.

A real viser server (port 0) builds the real panels; no browser is connected, so handles are driven
from the server side and a small recording client stands in for a tab where a method needs one.
Ranges are checked against the pydantic models' own field_info, never against the GUI's numbers.
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import viser

from app.gui.dashboard import Dashboard
from helpers import FakeEvent, RecordingClient, press

from app.gui.panels.gains import GROUPS, SYMBOLS
from app.gui.widgets.scene import MM, camera_params_from_pose
from handeye_core import presets as store
from handeye_core.arm import Arm
from handeye_core.camera import Camera
from handeye_core.params import GAIN_NAMES, AxisGains, CameraParams, Preset, field_info


def settle(d: Dashboard) -> Preset:
    """Let the runner pick up what was published; return the simulation's preset."""
    d.runner.tick(0.0)
    return d.runner.sim.preset


# -- controls generated from the models ------------------------------------------------------------

def test_every_gain_of_both_axes_has_a_control_with_the_model_range(dash: Dashboard) -> None:
    controls = dash.gains.controls
    assert set(controls) == {f"controller.{a}.{n}" for a in "xy" for n in GAIN_NAMES}
    for key, ctl in controls.items():
        name = key.rsplit(".", 1)[1]
        info = field_info(AxisGains, name)
        ui = info["ui"]
        main = ctl.handles[0]
        assert main.label == SYMBOLS[name]
        assert info["description"] in main.hint
        if ui["log"]:
            number, slider = ctl.handles
            assert isinstance(number, viser.GuiNumberHandle)
            assert slider.min == pytest.approx(math.log10(ui["min"]), abs=0.01)
            assert slider.max == pytest.approx(math.log10(ui["max"]), abs=0.01)
        else:
            assert isinstance(main, viser.GuiSliderHandle)
            assert (main.min, main.max, main.step) == (ui["min"], ui["max"], ui["step"])
        assert main.value == store.get_key(dash.editor.preset, key)


def test_gains_are_grouped_like_the_paper_and_x_comes_before_y(dash: Dashboard) -> None:
    assert [n for _, names in GROUPS for n in names] == list(
        ("r", "alpha0", "delta0", "b1", "alpha1", "delta1", "b2", "alpha2", "delta2",
         "k0", "alpha", "delta", "j_hat"))
    c = dash.gains.controls
    x_last = c["controller.x.j_hat"].handles[0]
    y_first = c["controller.y.r"].handles[0]
    # Containers: tabs "X axis", then "Y axis", each with one tab per block, in the paper's order.
    gui = dash.server.gui
    for axis, label in (("x", "X axis"), ("y", "Y axis")):
        blocks = dash.gains.block_tabs[axis]
        assert blocks._tab_labels == ("TD", "ESO", "NLSEF", "Ĵ")
        assert gui._container_handle_from_uuid[blocks._impl.parent_container_id]._label == label
        for group, names in GROUPS:
            for name in names:
                handle = c[f"controller.{axis}.{name}"].handles[0]
                tab = gui._container_handle_from_uuid[handle._impl.parent_container_id]
                assert tab._parent is blocks and group.startswith(tab._label + " (")
    assert dash.gains.axis_tabs._tab_labels == ("X axis", "Y axis")
    assert y_first is not None
    assert x_last is not None


def test_a_gain_change_reaches_the_running_simulation(dash: Dashboard) -> None:
    dash.runner.play()
    dash.runner.tick(0.05)
    t0 = dash.runner.view().t
    dash.gains.controls["controller.x.k0"].handles[0].value = 123.0
    p = settle(dash)
    assert p.controller.x.k0 == 123.0 and p.controller.y.k0 == 60.0
    dash.runner.tick(0.01)
    assert dash.runner.view().t > t0  # no restart
    assert "1 gain(s) differ" in dash.gains.diff.content


def test_log_slider_sets_the_gain_coarsely_and_the_number_box_follows(dash: Dashboard) -> None:
    number, slider = dash.gains.controls["controller.y.b2"].handles
    slider.value = 2.0
    assert settle(dash).controller.y.b2 == pytest.approx(100.0)
    assert number.value == pytest.approx(100.0)
    number.value = 37.25  # exact value in the box; the slider moves to its log
    assert settle(dash).controller.y.b2 == 37.25
    assert slider.value == pytest.approx(math.log10(37.25), abs=0.006)


def test_link_x_and_y_copies_and_then_writes_both_axes(dash: Dashboard) -> None:
    dash.gains.controls["controller.x.r"].handles[0].value = 50.0
    assert settle(dash).controller.y.r == 30.0
    dash.gains.link.value = True
    p = settle(dash)
    assert p.controller.y == p.controller.x  # turning the link on copies X to Y
    dash.gains.controls["controller.y.alpha"].handles[0].value = 0.5
    p = settle(dash)
    assert p.controller.x.alpha == p.controller.y.alpha == 0.5
    assert dash.gains.controls["controller.x.alpha"].handles[0].value == 0.5


def test_an_invalid_gain_is_refused_and_the_control_snaps_back(dash: Dashboard) -> None:
    before = dash.editor.preset
    slider = dash.gains.controls["controller.x.j_hat"].handles[0]
    assert slider.min <= 0.0 <= slider.max  # the model forbids 0 inside the slider range
    slider.value = 0.0
    assert dash.editor.preset == before
    assert slider.value == before.controller.x.j_hat
    problems = dash.editor.change({"controller.x.j_hat": 0.0})
    assert any("controller.x.j_hat" in line for line in problems)


def test_cross_field_rule_is_enforced(dash: Dashboard) -> None:
    before = dash.editor.preset
    problems = dash.editor.change({"camera.frame_period_s": 0.0015})  # not a multiple of 1 ms
    assert problems and "camera.frame_period_s" in problems[0]
    assert dash.editor.preset == before


def test_setup_controls_follow_the_models(dash: Dashboard) -> None:
    s = dash.setup.controls
    kind = s["scenario.kind"].handles[0]
    assert tuple(kind.options) == ("circle", "steps", "figure8", "square", "sine")
    for key, model, name in (("noise.sigma_px", "NoiseParams", "sigma_px"),
                             ("camera.delay_frames", "CameraParams", "delay_frames"),
                             ("robot.lag_tau_s", "RobotParams", "lag_tau_s")):
        from handeye_core import params as P
        ui = field_info(getattr(P, model), name)["ui"]
        h = s[key].handles[0]
        assert (h.min, h.max, h.step) == (ui["min"], ui["max"], ui["step"])
    for _ in range(5):
        dash.runner.step_once()
    t = settle(dash) and dash.runner.view().t
    assert t > 0.0
    kind.value = "square"  # a live change: the run carries on with the square from t
    assert settle(dash).scenario.kind == "square"
    assert dash.runner.view().t == t
    assert [(c.key, c.old, c.new, c.t_s) for c in dash.runner.changes] == [
        ("scenario.kind", "circle", "square", t)]
    assert dash.setup.kind_folders["square"].visible and not dash.setup.kind_folders["circle"].visible


def test_camera_pose_from_the_gizmo_round_trips() -> None:
    for form in ("world_to_camera", "camera_in_world"):
        params = CameraParams(pose_form=form, euler_deg=(10.0, -30.0, 120.0),
                              translation_mm=(100.0, -50.0, 900.0))
        cam = Camera.from_params(params)
        from app.gui.widgets.scene import camera_pose, wxyz_of
        R_cw, centre = camera_pose(cam)
        upd = camera_params_from_pose(params, wxyz_of(R_cw), centre * MM)
        again = Camera.from_params(params.model_copy(update={
            "euler_deg": tuple(upd["camera.euler_deg"]),
            "translation_mm": tuple(upd["camera.translation_mm"])}))
        np.testing.assert_allclose(again.R, cam.R, atol=1e-4)
        np.testing.assert_allclose(again.centre_mm, cam.centre_mm, atol=0.05)


def test_moving_the_camera_gizmo_moves_the_simulated_camera(dash: Dashboard) -> None:
    g = dash.scene.gizmo
    new_pos = np.asarray(g.position) + np.array([0.0, 0.1, 0.05])
    g.position = new_pos
    dash.scene._on_gizmo(FakeEvent(None))
    cam = Camera.from_params(settle(dash).camera)
    np.testing.assert_allclose(cam.centre_mm * MM, new_pos, atol=1e-4)


# -- presets -----------------------------------------------------------------------------------------

def test_save_refuses_bad_names_and_builtins(dash: Dashboard, client: RecordingClient,
                                             tmp_path: Path) -> None:
    for bad in ("../evil", "/tmp/evil", "a/b", ".hidden", "", "x" * 80):
        assert dash.presets.request_save(bad, client) == "refused"
    assert dash.presets.request_save("paper-simulation", client) == "refused"
    assert "built-in" in client.notes[-1][1]
    assert not (tmp_path.parent / "evil.toml").exists()
    assert list(tmp_path.iterdir()) == []


def test_save_writes_what_is_on_screen_and_asks_before_overwriting(
        dash: Dashboard, client: RecordingClient, tmp_path: Path) -> None:
    dash.gains.controls["controller.x.k0"].handles[0].value = 77.0
    assert dash.presets.request_save("mine", client) == "saved"
    path = tmp_path / "mine.toml"
    assert store.load(path) == dash.editor.preset
    assert "gains as in preset **mine**" in dash.gains.diff.content.lower()
    assert "mine" in dash.presets.dropdown.options
    original = path.read_bytes()
    dash.gains.controls["controller.x.k0"].handles[0].value = 88.0
    assert dash.presets.request_save("mine", client) == "confirm"
    assert path.read_bytes() == original  # nothing written before the user confirms
    modal, yes, no = dash.presets.pending_modal
    press(no, client)
    assert path.read_bytes() == original
    assert dash.presets.request_save("mine.toml", client) == "confirm"
    _, yes, _ = dash.presets.pending_modal
    press(yes, client)
    assert store.load(path).controller.x.k0 == 88.0


def test_load_a_builtin_restarts_with_it(dash: Dashboard, client: RecordingClient) -> None:
    dash.presets.dropdown.value = "paper-experiment (built-in)"
    assert dash.presets.load_selected(client)
    want = store.load_builtin("paper-experiment")
    assert dash.editor.preset == want and settle(dash) == want
    assert dash.gains.controls["controller.y.k0"].handles[0].value == want.controller.y.k0
    assert dash.runner.view().t == 0.0


def test_download_is_the_toml_of_the_screen(dash: Dashboard, client: RecordingClient) -> None:
    dash.gains.controls["controller.y.delta"].handles[0].value = 3.5
    dash.presets.download(client)
    name, content = client.downloads[-1]
    assert name.endswith(".toml")
    assert store.loads(content.decode()) == dash.editor.preset


GOOD = store.builtin_text("paper-simulation")
# One broken field each in an otherwise valid preset: the refusal must name that field.
BAD_UPLOADS = {
    "zero_jhat.toml": (GOOD.replace("j_hat = 0.9", "j_hat = 0.0", 1).encode(), "controller.x.j_hat"),
    "unknown.toml": (GOOD.replace("focal_mm = 6.0", "focal = 6.0").encode(), "camera.focal"),
    "range.toml": (GOOD.replace("alpha = 0.9", "alpha = 1.5").encode(), "controller.x.alpha"),
    "broken.toml": (b"[controller\nr = ", "invalid TOML"),
    "binary.toml": (b"\xff\xfe\x00", "not UTF-8"),
}


@pytest.mark.parametrize("filename", sorted(BAD_UPLOADS))
def test_a_broken_upload_is_refused_naming_the_field(dash: Dashboard, client: RecordingClient,
                                                     filename: str) -> None:
    content, needle = BAD_UPLOADS[filename]
    dash.gains.controls["controller.x.k0"].handles[0].value = 42.0
    before, gen = dash.editor.preset, dash.runner.view().generation
    assert not dash.presets.upload(filename, content, client)
    title, body = client.notes[-1]
    assert filename in title and needle in body
    assert dash.editor.preset == before
    assert dash.gains.controls["controller.x.k0"].handles[0].value == 42.0
    assert settle(dash) == before and dash.runner.view().generation == gen


def test_a_good_upload_replaces_the_screen(dash: Dashboard, client: RecordingClient) -> None:
    text = store.builtin_text("paper-experiment")
    assert dash.presets.upload("exp.toml", text.encode(), client)
    assert dash.editor.preset == store.load_builtin("paper-experiment")
    assert dash.presets.name.value == "exp"


def test_render_once_pushes_a_frame_without_error(dash: Dashboard) -> None:
    dash.runner.play()
    dash.runner.tick(0.1)
    view = dash.render_once()
    assert view.frame > 0
    img = dash.image_of(view)
    assert img.dtype == np.uint8 and img.ndim == 3
    assert view.t == pytest.approx(dash.runner.view().t)


# -- controller kind -------------------------------------------------------------------------------

def test_kind_switch_applies_live_and_shows_the_kinds_controls(dash: Dashboard) -> None:
    from handeye_core.laws.broyden import BroydenParams
    from handeye_core.laws.ibvs import IbvsParams
    from handeye_core.laws.ladrc import LadrcAxisGains
    from handeye_core.params import ControllerParams
    kind = dash.gains.kind.handles[0]
    assert tuple(kind.options) == tuple(
        str(a) for a in ControllerParams.model_fields["kind"].annotation.__args__)
    dash.runner.play()
    dash.runner.tick(0.05)
    t0 = dash.runner.view().t
    kind.value = "ibvs"
    p = settle(dash)
    assert p.controller.kind == "ibvs"
    dash.runner.tick(0.01)
    assert dash.runner.view().t > t0  # live: no restart
    assert not any(f.visible for f in dash.gains.adrc_folders)
    assert dash.gains.baseline_folders["ibvs"].visible
    assert not dash.gains.baseline_folders["ladrc"].visible
    assert "controller.kind" in dash.gains.diff.content
    c = dash.gains.baseline_controls
    # Ranges from the models: a log field (number + log10 slider), a linear slider, nested LADRC.
    number, slider = c["controller.ibvs.gain"].handles
    ui = field_info(IbvsParams, "gain")["ui"]
    assert slider.min == pytest.approx(math.log10(ui["min"]), abs=0.01)
    assert slider.max == pytest.approx(math.log10(ui["max"]), abs=0.01)
    step = c["controller.broyden.min_step_mm"].handles[0]
    ui = field_info(BroydenParams, "min_step_mm")["ui"]
    assert (step.min, step.max, step.step) == (ui["min"], ui["max"], ui["step"])
    b0 = c["controller.ladrc.y.b0"].handles[0]
    ui = field_info(LadrcAxisGains, "b0")["ui"]
    assert (b0.min, b0.max) == (ui["min"], ui["max"])
    number.value = 7.5
    assert settle(dash).controller.ibvs.gain == 7.5
    kind.value = "ladrc"
    assert settle(dash).controller.kind == "ladrc"
    assert dash.gains.baseline_folders["ladrc"].visible
    kind.value = "adrc"
    settle(dash)
    assert all(f.visible for f in dash.gains.adrc_folders)


def test_broyden_j0_text_refuses_bad_input_naming_the_field(dash: Dashboard,
                                                            client: Any) -> None:
    j0 = dash.gains.baseline_controls["controller.broyden.j0"].handles[0]
    before = dash.editor.preset
    j0.value = "1, 2, 3"  # three numbers for a 2x2 matrix
    assert dash.editor.preset == before and j0.value == "0.9, 0, 0, 0.9"
    j0.value = "1, 1, 1, 1"  # singular: the model refuses it
    assert dash.editor.preset == before and j0.value == "0.9, 0, 0, 0.9"
    problems = dash.editor.change({"controller.broyden.j0": [1, 1, 1, 1]})
    assert any("controller.broyden.j0" in p for p in problems)
    j0.value = "0.5, 0.1, 0, 0.6"
    assert settle(dash).controller.broyden.j0 == (0.5, 0.1, 0.0, 0.6)


def test_link_x_and_y_also_links_the_ladrc_axes(dash: Dashboard) -> None:
    dash.gains.link.value = True
    dash.gains.baseline_controls["controller.ladrc.x.omega_c"].handles[0].value = 20.0
    p = settle(dash)
    assert p.controller.ladrc.x.omega_c == p.controller.ladrc.y.omega_c == 20.0


# -- start: paused at t = 0 until the first tab ---------------------------------------------------

def test_the_run_waits_paused_at_t0_until_the_first_tab_connects(dash: Dashboard) -> None:
    from helpers import wait_for

    dash.start()
    time.sleep(0.5)  # the simulation thread ticks meanwhile
    view = dash.runner.view()
    assert (view.t, view.state) == (0.0, "paused")
    dash._on_connect(RecordingClient(dash.server.gui))  # what the first tab's connect runs
    wait_for(lambda: dash.runner.view().t > 0.05, what="the run to start")
    assert dash.runner.view().state == "playing"


def test_autoplay_plays_from_the_start(server, tmp_path) -> None:
    from helpers import wait_for

    server.gui.reset()
    server.scene.reset()
    d = Dashboard(server, store.load_builtin("paper-simulation"), "paper-simulation", tmp_path,
                  autoplay=True)
    d.start()
    try:
        wait_for(lambda: d.runner.view().t > 0.05, what="the run to start without a tab")
    finally:
        d.stop()


def test_serve_has_an_autoplay_option() -> None:
    import argparse

    from app.cli.serve import add_serve_arguments

    parser = argparse.ArgumentParser()
    add_serve_arguments(parser)
    assert parser.parse_args([]).autoplay is False
    assert parser.parse_args(["--autoplay"]).autoplay is True


def test_arm_only_fields_show_only_in_arm_kinematics(dash: Dashboard) -> None:
    handles = [h for key in ("arm.joint_speed_limit_deg_s", "arm.damping")
               for h in dash.setup.controls[key].handles]
    assert dash.editor.preset.robot.kinematics == "point"
    assert not any(h.visible for h in handles)
    dash.setup.controls["robot.kinematics"].handles[0].value = "arm"
    assert all(h.visible for h in handles)


def test_load_clears_the_trails_and_puts_the_hand_at_its_start_at_once(dash: Dashboard) -> None:
    dash.runner.play()
    for _ in range(20):
        dash.runner.tick(0.05)
    dash.render_once()
    assert len(dash.scene.hand_trail.points) > 10
    dash.runner.pause()
    dash.editor.replace(store.load_builtin("paper-experiment"), "paper-experiment")
    dash.runner.tick(0.0)  # the runner takes the new preset; paused: no step yet
    dash.render_once()
    p = dash.editor.preset
    start = Camera.from_params(p.camera).back_project(p.robot.start_px, p.robot.start_depth_mm)
    np.testing.assert_allclose(dash.scene.hand.position, start * 0.001, atol=1e-9)
    assert len(dash.scene.hand_trail.points) == 1  # one point: no trail


def test_the_default_view_sees_camera_arm_hand_and_target(dash: Dashboard) -> None:
    from app.gui.widgets.scene import work_space_points_mm

    p = dash.editor.preset
    f = dash.scene.framing(p)
    pts = work_space_points_mm(p, Camera.from_params(p.camera), Arm.from_params(p.arm)) * 0.001
    axis = (f.look_at - f.position) / np.linalg.norm(f.look_at - f.position)
    rays = (pts - f.position) / np.linalg.norm(pts - f.position, axis=1)[:, None]
    angles = np.arccos(np.clip(rays @ axis, -1.0, 1.0))
    assert angles.max() <= f.fov / 2.0 + 1e-9  # every point inside the vertical field of view
