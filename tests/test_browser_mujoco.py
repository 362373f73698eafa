"""The dashboard on the dynamic arm and the rendered camera (robot.kinematics = camera.measure =
"mujoco"), in a real browser: the [mujoco] keys are on screen and a value typed there reaches
MuJoCo's model, the 3D scene's arm is where MuJoCo has its bodies, and the image-plane panel shows
MuJoCo's rendered frame.

References: MuJoCo's own data (its body positions, its mass matrix for the servo gain), and the
rendered frame itself (the panel drawn with and without it). Needs MuJoCo and a renderer
(MUJOCO_GL=osmesa in CI), else skipped saying why.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from handeye_core import presets as store

from helpers import browser_marks, row_input, served_dashboard, wait_for

pytestmark = browser_marks()
mujoco = pytest.importorskip("mujoco", reason="MuJoCo is not installed (the mujoco extra)")

#: A 40 ms camera (each frame rendered), the law's 1 ms step kept with 40 substeps.
OVERRIDES = {"robot.kinematics": "mujoco", "camera.measure": "mujoco",
             "camera.frame_period_s": 0.04, "controller.substeps": 40,
             "mujoco.timestep_s": 0.002}


@pytest.fixture(scope="module")
def app(tmp_path_factory):
    from handeye_core.mujoco_plant import renderer_problem

    problem = renderer_problem()
    if problem is not None:
        pytest.skip(problem)
    preset = store.load_builtin("paper-simulation", OVERRIDES)
    with served_dashboard(tmp_path_factory.mktemp("presets"), preset, 5.0,
                          name="paper-simulation-mujoco") as started:
        yield started


@pytest.fixture(scope="module")
def page(app, open_page):
    _, server = app
    return open_page(server.get_port(), 1500, 900)


def _loop(dash):
    return dash.runner.sim._m.loops[0]


def _paused_after(dash, t_s: float) -> None:
    dash.runner.play()
    wait_for(lambda: dash.runner.view().t > t_s, timeout_s=240.0, what=f"the run past {t_s} s")
    dash.runner.pause()
    last = [-1.0]

    def still() -> bool:  # the runner's last chunk is done: the time stands
        t, last[0] = last[0], dash.runner.view().t
        time.sleep(0.5)
        return t == last[0]

    wait_for(still, timeout_s=60.0, what="the paused run to stand still")


def test_the_mujoco_keys_are_on_screen_and_a_typed_bandwidth_reaches_the_servos(app, page):
    dash, _ = app
    page.get_by_role("tab", name="Setup").click()
    page.get_by_text("Robot", exact=True).first.click()  # its folder starts closed
    ctl = dash.setup.controls["mujoco.servo_bandwidth_hz"]
    for key in ("mujoco.timestep_s", "mujoco.servo_bandwidth_hz", "mujoco.servo_delay_s"):
        handle = dash.setup.controls[key].handles[0]
        assert handle.visible
        page.locator(f'label[for="{handle._impl.uuid}"]').wait_for(state="visible",
                                                                    timeout=60_000)
    box = row_input(page, ctl.handles[0]).last  # a slider's number box
    box.fill("35")
    box.press("Enter")
    wait_for(lambda: dash.runner.preset.mujoco.servo_bandwidth_hz == 35.0, timeout_s=60.0,
             what="the typed bandwidth in the running preset")
    # a timestep that does not divide the 40 ms frame is refused in one line, nothing changed
    step = row_input(page, dash.setup.controls["mujoco.timestep_s"].handles[0]).last
    step.fill("0.003")
    step.press("Enter")
    page.get_by_text("does not divide the camera frame").first.wait_for(timeout=60_000)
    assert dash.runner.preset.mujoco.timestep_s == 0.002
    _paused_after(dash, dash.runner.view().t + 0.2)
    m = _loop(dash).plant.model
    d = mujoco.MjData(m)
    d.qpos[:] = np.radians(dash.runner.preset.arm.home_deg)
    mujoco.mj_forward(m, d)
    full = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, full)  # kv = 2 pi f_b I_jj (docs/mujoco.md)
    np.testing.assert_allclose(m.actuator_gainprm[:, 0], 2 * math.pi * 35.0 * np.diag(full),
                               rtol=1e-12)
    page.screenshot(path=str(_shot("mujoco-keys")))


def test_the_scene_arm_is_where_mujoco_has_its_bodies(app, page):
    dash, _ = app
    _paused_after(dash, dash.runner.view().t + 0.5)
    dash.render_once()
    model = _loop(dash).plant.model
    data = mujoco.MjData(model)
    data.qpos[:] = _loop(dash).plant.data.qpos
    mujoco.mj_kinematics(model, data)  # MuJoCo's own forward kinematics of its joint state
    shown = np.asarray(dash.scene.arm.node.batched_positions)  # metres
    for i in range(6):  # the housing of joint i+1 sits at body link(i+1)'s origin
        body = model.body(f"link{i + 1}").id
        np.testing.assert_allclose(shown[i], data.xpos[body], atol=1e-6)
    np.testing.assert_array_equal(dash.runner.view().q, _loop(dash).plant.data.qpos)


_PANEL_PIXELS = """() => {
  const img = [...document.querySelectorAll('img')].find(i => i.naturalWidth >= 300);
  if (!img || !img.complete) return null;
  const c = document.createElement('canvas');
  c.width = img.naturalWidth; c.height = img.naturalHeight;
  const g = c.getContext('2d'); g.drawImage(img, 0, 0);
  return [c.width, c.height, Array.from(g.getImageData(0, 0, c.width, c.height).data)];
}"""


def test_the_image_panel_shows_the_rendered_frame(app, page):
    """The panel as the page shows it matches the image view drawn on MuJoCo's frame, where that
    drawing differs from the one without the frame (the arm, the floor's edge, the lights)."""
    import dataclasses

    dash, _ = app
    page.get_by_role("tab", name="Live").click()
    _paused_after(dash, dash.runner.view().t + 0.5)
    view = dash.runner.view()
    assert view.camera_frame is not None and view.camera_frame.dtype == np.uint8
    with_frame = dash.image_of(view).astype(int)
    without = dash.image_of(dataclasses.replace(view, camera_frame=None)).astype(int)
    differ = np.abs(with_frame - without).max(axis=2) > 30
    assert differ.sum() > 300  # the frame shows something the plain drawing does not

    def shown() -> np.ndarray | None:
        got = page.evaluate(_PANEL_PIXELS)
        if got is None or (got[1], got[0]) != with_frame.shape[:2]:
            return None
        return np.asarray(got[2]).reshape(got[1], got[0], 4)[:, :, :3].astype(int)

    def matches() -> bool:
        img = shown()
        if img is None:
            return False
        near_frame = np.abs(img - with_frame).max(axis=2)[differ]
        near_plain = np.abs(img - without).max(axis=2)[differ]
        return bool(np.median(near_frame) < 12 and np.median(near_plain) > 30)

    wait_for(matches, timeout_s=60.0, what="the panel to show the rendered frame")
    page.add_style_tag(content=".mantine-Notification-root { display: none !important; }")
    page.wait_for_timeout(1500)  # the toasts out of the picture, the 3D view redrawn
    page.screenshot(path=str(_shot("mujoco-image-panel")))


def _shot(name: str):
    """Where a screenshot goes: $HANDEYE_SCREENSHOTS (to look at), else a temporary file."""
    import os
    import tempfile
    from pathlib import Path

    folder = Path(os.environ.get("HANDEYE_SCREENSHOTS") or tempfile.gettempdir())
    folder.mkdir(parents=True, exist_ok=True)
    return folder / f"{name}.png"
