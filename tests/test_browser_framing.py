"""The 3D scene's framing in a real browser, at 1280 x 800, 1920 x 1080 and 2560 x 1440, for every
shipped preset (one of each distinct work space: presets that share it share their views).

Three tabs, one per window size, in one browser. Each tab's view, as the browser reports its
camera, must show every scene object (arm, hand, target, both trails, the camera frustum and its
gizmo) inside the free area between the two panels, whose edges are measured in the page (not
assumed), and must fill it (no view framed for a narrower canvas). First for the preset the
dashboard started with (the tabs' first view), then for each other shipped preset as the Presets
tab's Load brings it (a view the user has not moved frames the loaded preset as a first view
would); a view the user moved is left alone, and Fit view frames it again.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from helpers import browser_marks, served_dashboard, wait_for

pytestmark = browser_marks()

SIZES = ((1280, 800), (1920, 1080), (2560, 1440))
#: The scene's bounding box spans at least this fraction of the free area, across or down (the
#: framing aims at 0.82; a view framed for the 1280 x 800 canvas spans under half of 1920's).
MIN_FILL = 0.6
PRESETS = sorted(p.stem for p in
                 (Path(__file__).resolve().parent.parent / "presets").glob("*.toml"))


def _one_per_work_space(names: list[str]) -> list[str]:
    """The first of ``names`` of each distinct work space: the points the scene frames and the
    direction it looks from (the view's framing is a function of those two and the window size
    alone, SceneView.framing), so presets that share both get the same views."""
    from handeye_core.arm import Arm
    from handeye_core.camera import Camera
    from handeye_core.presets import load_builtin

    from app.gui.widgets.scene_geometry import view_direction, work_space_points_mm

    seen: dict[bytes, str] = {}
    for name in names:
        p = load_builtin(name)
        cam = Camera.from_params(p.camera)
        key = np.concatenate([work_space_points_mm(p, cam, Arm.from_params(p.arm)).ravel(),
                              view_direction(cam.R[2])]).tobytes()
        seen.setdefault(key, name)
    return list(seen.values())


#: paper-simulation first (the dashboard's start), then each other distinct work space.
WORK_SPACES = _one_per_work_space(["paper-simulation", *[p for p in PRESETS
                                                         if p != "paper-simulation"]])

# The panels' inner edges in the page: the Live panel (holds "Image plane") and the main panel
# (holds "Fit view"), each the outermost ancestor narrower than half the window; and the 3D
# canvas (the widest canvas).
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
        yield dash, server


@pytest.fixture(scope="module")
def tabs(app, open_page):
    """One tab per size: (size, page, client), each connected and its camera reported."""
    dash, server = app
    out = []
    for size in SIZES:
        before = set(server.get_clients())
        page = open_page(server.get_port(), *size, timeout_ms=120_000)
        wait_for(lambda: set(server.get_clients()) - before, what="the tab to connect")
        client = server.get_clients()[(set(server.get_clients()) - before).pop()]
        out.append((size, page, client))
    return out


def scene_points_m(dash) -> dict[str, np.ndarray]:
    """Every drawn object's points, scene metres, from the nodes the server sent."""
    from handeye_core.camera import Camera

    from app.gui.widgets.scene_geometry import MM, camera_marks_mm

    sc = dash.scene
    cam = Camera.from_params(dash.editor.preset.camera)
    return {"arm": np.asarray(sc.arm.node.batched_positions, float),
            "hand": np.asarray(sc.hand.position, float)[None, :],
            "target": np.asarray(sc.target.position, float)[None, :],
            "hand trail": np.asarray(sc.hand_trail.points, float).reshape(-1, 3),
            "target trail": np.asarray(sc.target_trail.points, float).reshape(-1, 3),
            "frustum and gizmo": camera_marks_mm(cam) * MM}


def _camera_of(client) -> tuple[tuple[int, int], np.ndarray, np.ndarray, float]:
    cam = client.camera
    return ((cam.image_width, cam.image_height), np.asarray(cam.position, float),
            np.asarray(cam.look_at, float), float(cam.fov))


def _settled(client, page, hold_s: float = 1.0, timeout_s: float = 60.0) -> None:
    """Until the tab's reported camera is framed for its canvas (the canvas it reports has the
    shape of the page's) and stays put for ``hold_s``: the browser then has it."""
    def framed() -> bool:
        try:
            size, pos, _, _ = _camera_of(client)
        except AssertionError:  # viser: no camera message from the tab yet
            return False
        _, _, c_left, c_right, c_top, c_bottom = page.evaluate(_PANEL_EDGES)
        # The viewer may render below the page's resolution (a software-WebGL tab does): the
        # canvas it reports has the page canvas's shape, not always its size.
        return min(size) > 0 and abs(size[0] / size[1] * (c_bottom - c_top) / (c_right - c_left)
                                     - 1.0) < 0.01

    end = time.monotonic() + timeout_s
    last, since = None, time.monotonic()
    while time.monotonic() < end:
        now = _camera_of(client)[1] if framed() else None
        if now is None or last is None or np.abs(now - last).max() > 1e-9:
            last, since = now, time.monotonic()
        elif time.monotonic() - since >= hold_s:
            return
        time.sleep(0.1)
    size, pos, _, _ = _camera_of(client)
    raise AssertionError(f"the tab's view did not settle on a framing of its canvas: it reports "
                         f"{size} at {pos}, the page's canvas is "
                         f"{page.evaluate(_PANEL_EDGES)[2:]}")


def _check_in_free_area(dash, page, client, when: str) -> None:
    from app.gui.widgets.scene_geometry import project_ndc

    left, right, c_left, c_right, c_top, c_bottom = page.evaluate(_PANEL_EDGES)
    # The 3D canvas is the free area: between the panels, not under them.
    assert left <= c_left + 1 and c_right <= right + 1, (left, right, c_left, c_right)
    width, height = c_right - c_left, c_bottom - c_top
    _, position, look_at, fov = _camera_of(client)
    xs, ys = [], []
    for name, pts in scene_points_m(dash).items():
        ndc = project_ndc(pts, position, look_at, fov, width / height)
        x = c_left + (ndc[:, 0] + 1.0) / 2.0 * width
        y = c_top + (1.0 - ndc[:, 1]) / 2.0 * height
        assert np.isfinite(x).all(), f"{name} behind the viewer {when}"
        assert x.min() >= left and x.max() <= right, (
            f"{name} at x {x.min():.0f}..{x.max():.0f} px, outside the free area "
            f"{left:.0f}..{right:.0f} px {when}")
        assert y.min() >= c_top and y.max() <= c_bottom, (
            f"{name} at y {y.min():.0f}..{y.max():.0f} px, off the top or bottom "
            f"{c_top:.0f}..{c_bottom:.0f} px {when}")
        xs += [x.min(), x.max()]
        ys += [y.min(), y.max()]
    fill = max((max(xs) - min(xs)) / (right - left), (max(ys) - min(ys)) / (c_bottom - c_top))
    assert fill >= MIN_FILL, f"the scene spans only {fill:.0%} of the free area {when}"


def _settles_in_free_area(dash, page, client, when: str, timeout_s: float = 30.0) -> None:
    """:func:`_check_in_free_area` once the tab's view has settled; a Load's new framing can
    reach a loaded machine's tab after the old one held still for a second, so a view that is
    not yet in the free area is given until ``timeout_s`` to become so."""
    end = time.monotonic() + timeout_s
    while True:
        _settled(client, page)
        try:
            _check_in_free_area(dash, page, client, when)
            return
        except AssertionError:
            if time.monotonic() > end:
                raise
            time.sleep(0.5)


def _load(dash, name: str) -> None:
    from handeye_core.presets import load_builtin

    preset = load_builtin(name)
    dash.editor.replace(preset, name)  # what the Presets tab's Load does
    dash.runner.play()
    # A second of the loaded run (at x5): trails to frame.
    wait_for(lambda: dash.runner.view().preset == preset and dash.runner.view().t > 1.0, 120,
             f"{name}'s run to play")


def test_every_preset_is_framed_in_every_window_size(app, tabs) -> None:
    dash, _ = app
    assert len(WORK_SPACES) >= 3 and WORK_SPACES[0] == "paper-simulation"
    wait_for(lambda: dash.runner.view().t > 2.0, 120, "trails to draw")
    for name in WORK_SPACES:
        if name != "paper-simulation":
            _load(dash, name)
        for size, page, client in tabs:
            when = f"for {name} in a {size[0]}x{size[1]} window"
            _settles_in_free_area(dash, page, client, when)
            assert dash.scene.arm.node.opacity is None, f"the arm is see-through {when}"


def test_a_moved_view_stays_on_load_and_fit_view_frames_it_again(app, tabs) -> None:
    dash, _ = app
    size, page, client = tabs[1]
    other_size, other_page, other = tabs[0]
    _load(dash, "paper-simulation")
    _settled(client, page)
    moved = (3.0, 3.0, 0.2)
    client.camera.position = moved  # as a user's drag would
    client.camera.look_at = (2.0, 2.0, 0.0)
    set_at = client.camera.update_timestamp

    def reported() -> bool:
        # The browser's report of the moved camera (a report replaces the camera's state). A
        # report sent before the move reached the tab also changes the timestamp, and brings the
        # old view back: only a report of the moved camera counts.
        return (client.camera.update_timestamp != set_at
                and np.allclose(client.camera.position, moved, atol=1e-6))

    wait_for(reported, 60, "the tab to report the move")
    _load(dash, "paper-experiment")
    _settles_in_free_area(dash, other_page, other, "after a Load")  # an untouched view
    # frames the loaded preset ...
    assert np.allclose(client.camera.position, moved, atol=1e-6)  # ... a moved one stays
    page.get_by_role("button", name="Fit view", exact=True).click()
    wait_for(lambda: abs(client.camera.position[0] - 3.0) > 1e-3, what="Fit view")
    _settles_in_free_area(dash, page, client, "after Fit view")
