"""raster.py, the compiled render and detector, against imaging.py's OpenCV chain (the reference).

- over imaging's test cases (700-3000 mm, 0-16 deg off axis, sharp and blurred) and random poses,
  the frames are OpenCV's pixel for pixel and the detection equals cv2's within 1e-6 px;
- the blur is cv2.GaussianBlur's on 8 bits, on random images, for many sigmas;
- the lost rules (behind, outside or cut by the border, too small, not found) give imaging's words;
- the sensor noise: seeded per frame, and the detection's scatter is OpenCV's (its streams differ).
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from handeye_core import raster as RS
from handeye_core.camera import Camera
from handeye_core.imaging import Renderer, measure
from handeye_core.params import MarkerParams, Preset
from tests.test_imaging import _points

TOL_PX = 1e-6


def _camera() -> Camera:
    return Camera.from_params(Preset().camera)


def _mk(marker: MarkerParams, cam: Camera, seed: int = 0) -> np.ndarray:
    mk = np.zeros(RS.N_MK)
    RS.pack_marker(mk, marker, cam.width, cam.height, seed)
    return mk


def _both(cam: Camera, marker: MarkerParams, w: np.ndarray):
    """(OpenCV's detection and frame, the compiled (why, x, y, area) and frame)."""
    det, img = measure(Renderer(cam, marker), w)
    mine, got = RS.draw(_mk(marker, cam), cam.R, cam.t, cam.fx, cam.fy, w)
    return det, img, got, mine


@pytest.mark.parametrize("blur", [0.0, 1.0])
@pytest.mark.parametrize("size", [40.0, 15.0])
def test_the_imaging_cases_equal_opencv(blur, size):
    cam = _camera()
    marker = MarkerParams(size_mm=size, blur_px=blur)
    for depth, angle, w in _points(cam):
        det, img, got, mine = _both(cam, marker, w)
        assert det.found and got[0] == RS.FOUND, (depth, angle)
        assert np.array_equal(img, mine), (depth, angle)
        assert abs(got[1] - det.x_px) < TOL_PX and abs(got[2] - det.y_px) < TOL_PX
        assert got[3] == det.area_px


@pytest.mark.parametrize("marker", [
    MarkerParams(size_mm=90.0, blur_px=2.3), MarkerParams(size_mm=25.0, blur_px=0.3),
    MarkerParams(level=20, background=200, size_mm=30.0, blur_px=0.7),
    MarkerParams(size_mm=4.0, min_area_px=2.0)], ids=["large-blurred", "small", "dark", "tiny"])
def test_random_poses_in_the_image_equal_opencv(marker):
    cam = _camera()
    rng = np.random.default_rng(11)
    found = 0
    for _ in range(40):
        w = cam.back_project((rng.uniform(-250, 250), rng.uniform(-190, 190)),
                             rng.uniform(500, 3500))
        det, img, got, mine = _both(cam, marker, w)
        assert np.array_equal(img, mine)
        assert RS.WHY[got[0]] == det.why
        if det.found:
            found += 1
            assert abs(got[1] - det.x_px) < TOL_PX and abs(got[2] - det.y_px) < TOL_PX
    assert found > 10


@pytest.mark.parametrize("sigma", [0.05, 0.25, 0.5, 0.7, 1.0, 1.3, 2.5, 4.0, 7.7, 20.0])
def test_the_blur_is_opencvs_on_8_bits(sigma):
    rng = np.random.default_rng(3)
    img = rng.integers(0, 256, (37, 53)).astype(np.uint8)
    want = cv2.GaussianBlur(img, (0, 0), sigma, borderType=cv2.BORDER_REPLICATE)
    taps = RS.blur_taps(sigma)
    assert sum(taps) == 256 and len(taps) == (round(6 * sigma + 1) | 1)
    got = img.astype(np.int64).ravel()
    if len(taps) > 1:  # every row and column differs from the background (0 here)
        RS._blur(np.array(taps), len(taps), 0, got, 53, 0, 0, 53, 37, 0, 36, 0, 52,
                 np.zeros(got.size, dtype=np.int64))
    assert np.array_equal(got.reshape(37, 53), want)


def test_the_lost_rules_say_what_imaging_says():
    cam = _camera()
    marker = MarkerParams(size_mm=40.0)
    behind = cam.centre_mm - 200.0 * cam.R[2]
    edge = cam.back_project((cam.width / 2 - 3.0, 0.0), 1500.0)
    right = cam.back_project((cam.width, 0.0), 1500.0)
    for w in (behind, edge, right):
        det, _, got, _ = _both(cam, marker, w)
        assert not det.found and RS.WHY[got[0]] == det.why
    tiny = MarkerParams(size_mm=2.0, min_area_px=10.0)
    det, _, got, _ = _both(cam, tiny, cam.back_project((0.0, 0.0), 3000.0))
    assert not det.found and RS.WHY[got[0]] == det.why
    # many poses across the image border: the same verdict every time
    rng = np.random.default_rng(5)
    seen = set()
    for _ in range(150):
        w = cam.back_project((rng.uniform(-340, 340), rng.uniform(-280, 280)),
                             rng.uniform(300, 3000))
        det, _, got, _ = _both(cam, MarkerParams(size_mm=20.0, min_area_px=60.0), w)
        assert RS.WHY[got[0]] == det.why
        seen.add(det.why)
    assert seen == {"", "outside the image", "not found", "too small"}


def test_sensor_noise_is_seeded_per_frame_and_scatters_as_opencvs():
    cam = _camera()
    marker = MarkerParams(size_mm=40.0, sensor_noise_dn=8.0, blur_px=0.7)
    w = cam.back_project((40.0, -25.0), 1500.0)
    mk = _mk(marker, cam, seed=3)
    a, da = RS.draw(mk, cam.R, cam.t, cam.fx, cam.fy, w, frame=7)
    b, db = RS.draw(mk, cam.R, cam.t, cam.fx, cam.fy, w, frame=7)
    c, _ = RS.draw(mk, cam.R, cam.t, cam.fx, cam.fy, w, frame=8)
    assert np.array_equal(a, b) and da == db and not np.array_equal(a, c)
    # the noise on the background of the window: OpenCV's rounded Gaussian of 8 DN
    ref = Renderer(cam, marker, 3).render(w)[0]
    corner = (slice(0, 8), slice(0, 8))
    ys, xs = np.nonzero(np.abs(a.astype(int) - marker.background) > 0)
    win = a[ys.min():ys.min() + 8, xs.min():xs.min() + 8].astype(float) - marker.background
    assert abs(win.std() - ref[corner].std()) < 2.0 and abs(win.mean()) < 2.0
    # the detection's scatter over frames, against OpenCV's over seeds
    n = 150
    mine = np.array([RS.draw(mk, cam.R, cam.t, cam.fx, cam.fy, w, frame=f)[1][1:3]
                     for f in range(n)])
    theirs = np.array([[d.x_px, d.y_px] for d in
                       (measure(Renderer(cam, marker, s), w)[0] for s in range(n))])
    truth = np.array([40.0, -25.0])
    for axis in range(2):
        sm, so = mine[:, axis].std(), theirs[:, axis].std()
        assert 0.75 < sm / so < 1.33, (axis, sm, so)
        # the means agree within the standard error of their difference (4 sigma)
        assert abs(mine[:, axis].mean() - theirs[:, axis].mean()) < 4 * math.hypot(sm, so) / \
            math.sqrt(n)
    assert np.abs(mine - truth).max() < 0.5


def test_a_projection_run_compiles_none_of_the_render(tmp_path):
    """With an empty kernel cache, a projection-mode run compiles the kernel without raster.py's
    render and detector (advance_one's literal image = 0): a fresh install's first run is not
    slowed by image mode; an image-mode run then compiles them."""
    import json
    import os
    import subprocess
    import sys
    from pathlib import Path

    code = """
import json, sys
from numba.core import event
compiled = []
class Seen(event.Listener):
    def on_start(self, e): compiled.append(str(e.data.get("dispatcher")))
    def on_end(self, e): pass
event.register("numba:compile", Seen())
from handeye_core.presets import load_builtin
from handeye_core.sim import Simulation
p = load_builtin("paper-simulation", {"scenario.duration_s": 0.05})
Simulation(p).run()
before = list(compiled)
Simulation(load_builtin("paper-simulation", {"scenario.duration_s": 0.05,
                                              "camera.measure": "image"})).run()
print(json.dumps({"projection": before, "image": compiled[len(before):]}))
"""
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba"))
    out = subprocess.run([sys.executable, "-c", code], cwd=Path(__file__).resolve().parent.parent,
                         env=env, capture_output=True, text=True, timeout=300, check=True)
    got = json.loads(out.stdout.strip().splitlines()[-1])
    render = {f"<function {name} " for name in ("render", "_fill", "_detect", "_blur")}

    def names(seen: list[str]) -> set[str]:
        return {r for r in render if any(r in d for d in seen)}

    assert any("advance_one" in d for d in got["projection"])
    assert names(got["projection"]) == set() and names(got["image"]) == render
