"""frame_loop.py, OpenCV's reference loop, and the kernel's image mode checked against it.

- with the exact projection as its measure it reproduces the compiled kernel's trace (so the law,
  the target, the noise, the delay line, the hand and the metrics are the kernel's own);
- the kernel's image mode (raster.py) gives the reference loop's trace, lost frames, statuses and
  metrics, through OpenCV's render and detector, under events and losses too;
- rendered and detected, the paper's circle is still caught and tracked;
- lost frames hand the law the last measurement, are marked in the lost column, and more than
  camera.max_lost_frames of them in a row stop the run as lost (metrics and validation say so);
- batches (and so sweeps, tunes and studies, which run through them) dispatch image members.
"""

from __future__ import annotations

import numpy as np
import pytest

from handeye_core.camera import Camera
from handeye_core.batch import run_batch
from handeye_core.frame_loop import ExactProjection, FrameLoop
from tests.test_events import SEQUENCE, _with
from handeye_core.metrics import check_expect
from handeye_core.presets import load_builtin
from handeye_core.sim import Simulation
from handeye_core.trace import IMAGE_COLUMNS, INDEX

FAST = {"camera.frame_period_s": 0.01, "controller.substeps": 10}  # 10 ms frames, ADRC at 1 ms


def _image(name: str, **overrides):
    return load_builtin(name, {"camera.measure": "image", **overrides})


@pytest.mark.parametrize("name, overrides", [
    ("paper-simulation", {"scenario.duration_s": 3.0, "camera.delay_frames": 3}),
    ("square-arm", {"scenario.duration_s": 2.0}),
    ("paper-simulation", {"scenario.duration_s": 3.0, "robot.speed_limit_mm_s": 100.0}),
    ("ladrc-circle", {"scenario.duration_s": 3.0, "robot.speed_limit_mm_s": 60.0}),
    ("paper-experiment", {}),
    ("broyden-circle", {"scenario.duration_s": 2.0}),
])
def test_the_loop_with_the_exact_projection_reproduces_the_kernel(name, overrides):
    ref = Simulation(load_builtin(name, overrides))
    want = ref.run()
    p = _image(name, **overrides)
    sim = Simulation(p)
    sim._m.loops[0] = FrameLoop(p, ExactProjection(p))
    got = sim.run()
    assert got.trace.data.shape == (len(want.trace), len(IMAGE_COLUMNS))
    scale = np.max(np.abs(want.trace.data), axis=0)
    assert (np.abs(got.trace.data[:, :18] - want.trace.data) <= 1e-9 * scale).all()
    assert (got.trace["lost"] == 0).all()
    assert (sim.status, sim.event_t) == (ref.status, ref.event_t)
    assert got.metrics.effort_rms_mm_s == pytest.approx(want.metrics.effort_rms_mm_s, rel=1e-9)


def test_the_paper_circle_is_caught_and_tracked_in_image_mode():
    p = _image("paper-simulation", **FAST, **{"scenario.duration_s": 25.0})
    res = Simulation(p).run()
    m = res.metrics
    assert m.status == "finished" and m.lost_frames == 0
    assert m.catch_up_s is not None and m.catch_up_s < 9.0  # the preset's [expect]
    assert max(m.steady_rms_px) < 2.0
    # the measurement is the detection plus the preset's Gaussian noise (sigma 5/3, clip 5)
    e = res.trace["pm_x"] - res.trace["p_x"]
    assert 1.3 < e.std() < 2.0 and np.abs(e).max() < 5.5


def test_lost_frames_hold_the_last_measurement_and_stop_the_run_as_lost():
    # the target's circle leaves the image (radius 400 px > 256 px half-height): the hand follows
    p = _image("paper-simulation", **FAST, **{"scenario.circle.radius_px": 400.0,
                                              "camera.max_lost_frames": 5, "noise.sigma_px": 0.0})
    sim = Simulation(p)
    res = sim.run()
    lost = res.trace["lost"]
    assert sim.status == "lost"
    assert lost[-5:].tolist() == [1.0] * 5 and lost[-6] == 0.0  # 5 tolerated, the 6th stops it
    held = res.trace.data[-6:, [INDEX["pm_x"], INDEX["pm_y"]]]
    assert (held == held[0]).all()  # the law was given the last detection
    m = res.metrics
    assert m.status == "lost" and m.lost_frames == 5
    assert m.lost_at_s == pytest.approx(res.trace["t"][-1] + p.frame_dt_s)
    assert "not detected for 6 frames" in m.lost_reason and "max_lost_frames = 5" in m.lost_reason
    failed = [c.name for c in check_expect(m, p.expect) if not c.ok]
    assert "lost" in failed


def test_a_short_loss_is_ridden_through():
    p = _image("paper-simulation", **FAST, **{"scenario.circle.radius_px": 400.0,
                                              "camera.max_lost_frames": 100000,
                                              "scenario.duration_s": 4.0})
    res = Simulation(p).run()
    assert res.metrics.status == "finished" and res.metrics.lost_frames > 10


def test_batches_dispatch_image_members_beside_kernel_members():
    base = {**FAST, "scenario.duration_s": 2.0}
    presets = [load_builtin("paper-simulation", base), _image("paper-simulation", **base),
               _image("ladrc-circle", **base), load_builtin("ibvs-circle", base)]
    got = run_batch(presets, record=(1,))
    for p, m in zip(presets, got.metrics):
        assert m == Simulation(p).run().metrics
    assert got.traces[1].columns == IMAGE_COLUMNS


def test_run_and_validate_report_the_lost_status(tmp_path, capsys):
    from app.cli.main import main
    from handeye_core.presets import save

    p = _image("paper-simulation", **FAST, **{"scenario.circle.radius_px": 400.0,
                                              "camera.max_lost_frames": 5})
    path = tmp_path / "lost.toml"
    save(p, path)
    assert main(["run", str(path)]) == 1
    assert "lost at t = " in capsys.readouterr().out
    assert main(["validate", str(path)]) == 1
    out = capsys.readouterr().out
    assert "FAIL" in out and "lost at" in out and "marker lost: the marker was not detected" in out


def test_image_mode_switched_on_and_off_live_keeps_one_trace():
    p = load_builtin("paper-simulation", {**FAST, "scenario.duration_s": 1.0})
    image = _image("paper-simulation", **FAST, **{"scenario.duration_s": 1.0})
    sim = Simulation(p)
    sim.advance(30)
    sim.set_params(image)
    sim.advance(30)
    sim.set_params(p)
    res = sim.run()
    assert res.trace.columns == IMAGE_COLUMNS and len(res.trace) == 100
    ref = Simulation(p).run().trace.data  # the same noise; the detector differs by < 0.3 px
    pm = [INDEX["pm_x"], INDEX["pm_y"]]
    assert np.array_equal(res.trace.data[:30, :18], ref[:30])
    assert np.abs(res.trace.data[30:60][:, pm] - ref[30:60][:, pm]).max() < 1.0
    assert (res.trace["lost"] == 0).all()


def test_a_marker_never_seen_stops_the_run_at_once():
    p = _image("paper-simulation", **FAST, **{"marker.size_mm": 1.0, "marker.min_area_px": 20.0})
    sim = Simulation(p)
    res = sim.run()
    assert sim.status == "lost" and len(res.trace) == 0 and sim.event_t == 0.0
    assert res.metrics.lost_reason.startswith("the marker was not detected in the first frame")


def test_a_lost_run_keeps_its_status_when_image_mode_is_switched_off():
    p = _image("paper-simulation", **FAST, **{"scenario.circle.radius_px": 400.0,
                                              "camera.max_lost_frames": 2})
    sim = Simulation(p)
    sim.run()
    assert sim.status == "lost"
    sim.set_params(load_builtin("paper-simulation", FAST))
    assert sim.status == "lost" and sim.reason and sim.metrics().status == "lost"


def _reference(p):
    """The run of image-mode preset p through the Python loop and OpenCV (frame_loop.py)."""
    sim = Simulation(p)
    sim._m.loops[0] = FrameLoop(p)
    return sim, sim.run()


@pytest.mark.parametrize("name, overrides", [
    ("paper-simulation", {**FAST, "scenario.duration_s": 4.0, "camera.delay_frames": 2}),
    ("paper-simulation", {"scenario.duration_s": 1.5, "marker.blur_px": 1.0}),
    ("square-arm", {"scenario.duration_s": 2.0, "marker.size_mm": 25.0}),
    ("ibvs-circle", {"scenario.duration_s": 2.0, "marker.level": 20, "marker.background": 200}),
    ("paper-simulation", {**FAST, "scenario.circle.radius_px": 400.0,
                          "camera.max_lost_frames": 8, "noise.sigma_px": 0.0}),
    ("paper-simulation", {**FAST, "scenario.circle.radius_px": 400.0,
                          "camera.max_lost_frames": 100000, "scenario.duration_s": 4.0}),
], ids=["paper", "blurred", "arm", "ibvs-dark", "lost", "ridden-through"])
def test_the_kernels_image_mode_equals_the_opencv_loop(name, overrides):
    p = _image(name, **overrides)
    ref_sim, ref = _reference(p)
    sim = Simulation(p)
    got = sim.run()
    assert got.trace.columns == IMAGE_COLUMNS and got.trace.data.shape == ref.trace.data.shape
    assert np.array_equal(got.trace["lost"], ref.trace["lost"])
    a, b = got.trace.data, ref.trace.data
    scale = np.nanmax(np.abs(b), axis=0)
    same = (np.abs(a - b) <= 1e-9 * scale) | (np.isnan(a) & np.isnan(b))
    assert same.all()
    assert (sim.status, sim.event_t, sim.reason) == (ref_sim.status, ref_sim.event_t,
                                                     ref_sim.reason)
    assert got.metrics.lost_frames == ref.metrics.lost_frames
    assert got.metrics.lost_reason == ref.metrics.lost_reason
    assert got.metrics.effort_rms_mm_s == pytest.approx(ref.metrics.effort_rms_mm_s, rel=1e-9)


def test_the_kernels_image_mode_equals_the_opencv_loop_under_events():
    """Dropouts, image offsets and camera bumps: the same rules on both."""
    p = _with(SEQUENCE, **{"scenario.duration_s": 4.0, "camera.measure": "image"})
    _, ref = _reference(p)
    got = Simulation(p).run()
    scale = np.nanmax(np.abs(ref.trace.data), axis=0)
    assert (np.abs(got.trace.data - ref.trace.data) <= 1e-9 * scale).all()
    for a, b in zip(got.metrics.events, ref.metrics.events):
        assert a.peak_px == pytest.approx(b.peak_px, rel=1e-9)


def test_a_hand_behind_the_camera_is_lost_in_the_kernel_as_in_the_loop():
    p = _image("paper-simulation", **FAST, **{"scenario.duration_s": 1.0})
    runs = []
    for loop in (False, True):
        sim = Simulation(p)
        if loop:
            sim._m.loops[0] = FrameLoop(p)
        sim.advance(20)
        cam = Camera.from_params(p.camera)
        sim.place_hand(cam.centre_mm - 100.0 * cam.R[2])  # behind the camera
        runs.append((sim, sim.run()))
    (k, rk), (r, rr) = runs
    assert k.status == r.status == "lost" and k.reason == r.reason
    assert "behind the camera" in k.reason
    assert np.isnan(rk.trace["p_x"][-1]) and np.array_equal(rk.trace["lost"], rr.trace["lost"])


def test_image_members_run_in_the_kernel_not_in_python():
    p = _image("paper-simulation", **FAST, **{"scenario.duration_s": 0.5})
    sim = Simulation(p)
    sim.run()
    assert sim._m.loops == {} and sim.status == "finished"
    frame = sim.camera_frame()
    assert frame is not None and frame[0].shape == (p.camera.image_size_px[1],
                                                    p.camera.image_size_px[0])
