"""The 3D scene's framing in a real browser, at 1280 x 800 and 1920 x 1080.

At first load and after "Fit view", every scene object (arm, hand, target, both trails, the camera
frustum and its gizmo) projects, through the tab's own 3D camera as the browser reports it, inside
the free area between the two panels, whose edges are measured in the page (not assumed).
"""

from __future__ import annotations

import numpy as np
import pytest

from helpers import browser_marks, served_dashboard, wait_for

pytestmark = browser_marks()

# The panels' inner edges in the page: the Live panel (holds "Image plane") and the main panel
# (holds "Fit view"), each the outermost ancestor narrower than half the window.
_PANEL_EDGES = """() => {
  const panelOf = (text) => {
    const el = [...document.querySelectorAll('*')].find(e => e.childElementCount === 0
                                                   && (e.textContent || '').trim() === text);
    let best = null;
    for (let a = el; a && a !== document.body; a = a.parentElement) {
      const r = a.getBoundingClientRect();
      if (r.width > 0 && r.width < window.innerWidth / 2 && r.height > window.innerHeight / 2)
        best = r;
    }
    return best;
  };
  const left = panelOf('Image plane (target ring, hand disc, error red)');
  const right = panelOf('Fit view');
  const canvas = [...document.querySelectorAll('canvas')].reduce(
      (a, c) => (c.getBoundingClientRect().width > (a ? a.getBoundingClientRect().width : 0)
                 ? c : a), null).getBoundingClientRect();
  return [left.right, right.left, canvas.left, canvas.right, canvas.top, canvas.bottom];
}"""


@pytest.fixture(scope="module")
def app(tmp_path_factory):
    with served_dashboard(tmp_path_factory.mktemp("presets")) as (dash, server):
        dash.runner.set_speed(5.0)
        dash.runner.play()
        wait_for(lambda: dash.runner.view().t > 6.0, 120, "trails to draw")
        dash.runner.pause()
        yield dash, server


def scene_points_m(dash) -> dict[str, np.ndarray]:
    """Every drawn object's points, scene metres, from the nodes the server sent."""
    from handeye_core.camera import Camera

    from app.gui.widgets.scene import MM, camera_marks_mm

    sc = dash.scene
    cam = Camera.from_params(dash.editor.preset.camera)
    return {"arm": np.asarray(sc.arm.node.batched_positions, float),
            "hand": np.asarray(sc.hand.position, float)[None, :],
            "target": np.asarray(sc.target.position, float)[None, :],
            "hand trail": np.asarray(sc.hand_trail.points, float).reshape(-1, 3),
            "target trail": np.asarray(sc.target_trail.points, float).reshape(-1, 3),
            "frustum and gizmo": camera_marks_mm(cam) * MM}


def _check_in_free_area(dash, page, client, when: str) -> None:
    from app.gui.widgets.scene import project_ndc

    left, right, c_left, c_right, c_top, c_bottom = page.evaluate(_PANEL_EDGES)
    # The 3D canvas is the free area: between the panels, not under them.
    assert left <= c_left + 1 and c_right <= right + 1, (left, right, c_left, c_right)
    width, height = c_right - c_left, c_bottom - c_top
    cam = client.camera
    for name, pts in scene_points_m(dash).items():
        ndc = project_ndc(pts, np.asarray(cam.position), np.asarray(cam.look_at), cam.fov,
                          width / height)
        x = c_left + (ndc[:, 0] + 1.0) / 2.0 * width
        y = c_top + (1.0 - ndc[:, 1]) / 2.0 * height
        assert np.isfinite(x).all(), f"{name} behind the viewer {when}"
        assert x.min() >= left and x.max() <= right, (
            f"{name} at x {x.min():.0f}..{x.max():.0f} px, outside the free area "
            f"{left:.0f}..{right:.0f} px of a {width}x{height} window {when}")
        assert y.min() >= c_top and y.max() <= c_bottom, f"{name} off the top or bottom {when}"


def _reported(client) -> bool:
    try:
        return client.camera.image_width > 0
    except AssertionError:  # viser: no camera message from the tab yet
        return False


@pytest.mark.parametrize("size", [(1280, 800), (1920, 1080)])
def test_the_scene_is_in_view_between_the_panels(app, open_page, size) -> None:
    dash, server = app
    before = set(server.get_clients())
    page = open_page(server.get_port(), *size)
    wait_for(lambda: set(server.get_clients()) - before, what="the tab to connect")
    client = server.get_clients()[(set(server.get_clients()) - before).pop()]
    # The camera the browser reports (its initial view: the server's initial camera).
    wait_for(lambda: _reported(client), what="the tab's camera")
    _check_in_free_area(dash, page, client, "at first load")
    # Move the view away, then Fit view brings everything back for this window's size.
    client.camera.position = (3.0, 3.0, 0.2)
    client.camera.look_at = (2.0, 2.0, 0.0)
    page.get_by_role("button", name="Fit view", exact=True).click()
    wait_for(lambda: abs(client.camera.position[0] - 3.0) > 1e-3, what="Fit view")
    _check_in_free_area(dash, page, client, "after Fit view")
    page.close()
