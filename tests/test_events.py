"""Disturbance events ([[disturbance]], handeye_core/events.py) in the kernel and image mode."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from handeye_core.batch import run_batch
from handeye_core.camera import Camera
from handeye_core.errors import PresetError
from handeye_core.frame_loop import ExactProjection, FrameLoop
from handeye_core.metrics import trace_event_metrics
from handeye_core.params import Preset
from handeye_core.presets import load_builtin, preset_from_dict, to_dict
from handeye_core.sim import Simulation

AXES = {"x": 0, "y": 1, "z": 2}


def _with(events: list[dict], name: str = "paper-simulation", **over) -> Preset:
    data = to_dict(load_builtin(name, over))
    data["disturbance"] = events
    return preset_from_dict(data)


def _run(p: Preset):
    return Simulation(p).run()


def _w(trace) -> np.ndarray:
    return np.column_stack([trace["w_x"], trace["w_y"], trace["w_z"]])


@pytest.mark.parametrize("shape", ["step", "ramp", "sine"])
def test_an_input_adds_its_velocity_to_the_hands_motion(shape):
    """A point hand without lag moves (u + d(t)) dt each step: with d the step, ramp or sine of
    the event on robot y, and nothing outside [t0, t1)."""
    ev = {"kind": "input", "t0_s": 2.0, "t1_s": 3.0, "shape": shape,
          "amplitude_mm_s": [0.0, 25.0, -10.0], "frequency_hz": 2.0}
    p = _with([ev], **{"scenario.duration_s": 4.0})
    tr = _run(p).trace
    t, w = tr["t"], _w(tr)
    dt = p.frame_dt_s  # one hand step per frame in this preset
    moved = np.diff(w, axis=0) / dt
    u = np.zeros_like(moved)
    ix, iy = (AXES[a] for a in p.robot.axis_map)
    u[:, ix], u[:, iy] = tr["u_x"][:-1], tr["u_y"][:-1]
    tk = t[:-1]
    inside = (tk >= 2.0 - 1e-9) & (tk < 3.0 - 1e-9)
    k = {"step": np.ones_like(tk), "ramp": (tk - 2.0) / 1.0,
         "sine": np.sin(2 * math.pi * 2.0 * (tk - 2.0))}[shape]
    want = u + np.where(inside, k, 0.0)[:, None] * np.array([0.0, 25.0, -10.0])
    np.testing.assert_allclose(moved, want, rtol=1e-9, atol=1e-6)


def test_a_plant_gain_scales_the_hands_motion_from_its_start():
    p = _with([{"kind": "plant_gain", "t0_s": 1.5, "factor": 0.4}], **{"scenario.duration_s": 3.0})
    tr = _run(p).trace
    moved = np.diff(_w(tr), axis=0) / p.frame_dt_s
    ix, iy = (AXES[a] for a in p.robot.axis_map)
    gain = np.where(tr["t"][:-1] >= 1.5 - 1e-9, 0.4, 1.0)
    np.testing.assert_allclose(moved[:, ix], gain * tr["u_x"][:-1], rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(moved[:, iy], gain * tr["u_y"][:-1], rtol=1e-9, atol=1e-9)


def test_a_camera_bump_moves_the_camera_that_sees_the_hand():
    """After the bump the true image position is OpenCV's projection of the hand through the
    camera turned about its own x, y, z axes and moved in the world (built here with scipy)."""
    rot, move = [1.5, -2.0, 3.0], [20.0, -10.0, 30.0]
    p = _with([{"kind": "camera_bump", "t0_s": 1.0, "rotation_deg": rot, "translation_mm": move}],
              **{"scenario.duration_s": 2.0})
    tr = _run(p).trace
    cam = Camera.from_params(p.camera)
    turn = Rotation.from_euler("XYZ", rot, degrees=True).as_matrix()  # intrinsic x, then y, z
    R = turn.T @ cam.R
    t_ = -R @ (-cam.R.T @ cam.t + np.array(move))
    K = np.array([[cam.fx, 0, 0], [0, cam.fy, 0], [0, 0, 1.0]])
    for R_, t_v, when in ((cam.R, cam.t, tr["t"] < 1.0 - 1e-9), (R, t_, tr["t"] >= 1.0 - 1e-9)):
        pts, _ = cv2.projectPoints(_w(tr)[when], cv2.Rodrigues(R_)[0], t_v, K, None)
        np.testing.assert_allclose(pts[:, 0, :], np.column_stack([tr["p_x"], tr["p_y"]])[when],
                                   atol=1e-6)


def test_a_dropout_holds_the_measurement_and_an_offset_shifts_it():
    p = _with([{"kind": "dropout", "t0_s": 1.0, "t1_s": 1.3},
               {"kind": "image_offset", "t0_s": 2.0, "t1_s": 2.5, "offset_px": [7.0, -3.0]}],
              **{"scenario.duration_s": 3.0, "noise.sigma_px": 0.0})
    tr = _run(p).trace
    t = tr["t"]
    pm = np.column_stack([tr["pm_x"], tr["pm_y"]])
    pt = np.column_stack([tr["p_x"], tr["p_y"]])
    held = (t >= 1.0 - 1e-9) & (t < 1.3 - 1e-9)
    first = np.flatnonzero(held)[0]
    assert np.all(pm[held] == pm[first - 1])  # the last measurement before the dropout
    assert np.abs(pt[held] - pm[held]).max() > 0.1  # while the hand moved on
    off = (t >= 2.0 - 1e-9) & (t < 2.5 - 1e-9)
    np.testing.assert_allclose(pm[off] - pt[off], np.tile([7.0, -3.0], (off.sum(), 1)), atol=1e-9)
    clean = ~(held | off)
    np.testing.assert_allclose(pm[clean], pt[clean], atol=1e-9)  # no noise, no event


SEQUENCE = [{"kind": "input", "t0_s": 1.0, "t1_s": 1.5, "amplitude_mm_s": [0.0, 40.0, 0.0]},
            {"kind": "camera_bump", "t0_s": 1.8, "rotation_deg": [0.0, 1.0, 0.0]},
            {"kind": "plant_gain", "t0_s": 2.2, "factor": 1.5},
            {"kind": "dropout", "t0_s": 2.6, "t1_s": 2.8},
            {"kind": "image_offset", "t0_s": 3.0, "t1_s": 3.4, "offset_px": [5.0, 0.0]}]


@pytest.mark.parametrize("name", ["paper-simulation", "square-arm", "ladrc-circle",
                                  "ibvs-circle"])
def test_the_events_metrics_online_equal_their_definition_on_the_trace(name):
    p = _with(SEQUENCE, name, **{"scenario.duration_s": 4.0})
    res = _run(p)
    want = trace_event_metrics(res.trace, p.disturbance, p.metrics.band_px, p.frame_dt_s)
    assert len(res.metrics.events) == len(SEQUENCE)
    for got, ref in zip(res.metrics.events, want):
        assert (got.kind, got.t0_s) == (ref.kind, ref.t0_s)
        assert got.peak_px == pytest.approx(ref.peak_px, rel=1e-12)
        assert got.iae_px_s == pytest.approx(ref.iae_px_s, rel=1e-9)
        assert got.recovery_s == pytest.approx(ref.recovery_s, abs=1e-9) or (
            got.recovery_s is None and ref.recovery_s is None)


def test_recovery_is_until_the_error_stays_in_the_band():
    """On a trace made by hand: |e| 0, 8, 6, 2, 9, 1, 1 px at 0.1 s frames, band 5 px."""
    from handeye_core.trace import COLUMNS, Trace

    e = [0.0, 8.0, 6.0, 2.0, 9.0, 1.0, 1.0]
    rows = np.zeros((len(e), len(COLUMNS)))
    rows[:, COLUMNS.index("t")] = 0.1 * np.arange(len(e))
    rows[:, COLUMNS.index("p_x")] = e
    p = _with([{"kind": "dropout", "t0_s": 0.1, "t1_s": 0.2}], **{"scenario.duration_s": 1.0})
    (m,) = trace_event_metrics(Trace(rows), p.disturbance, 5.0, 0.1)
    assert m.peak_px == 9.0
    assert m.recovery_s == pytest.approx(0.4 + 0.1 - 0.1)  # the last frame over 5 px ends at 0.5
    assert m.iae_px_s == pytest.approx(0.1 * sum(e[1:]))
    (still,) = trace_event_metrics(Trace(rows[:5]), p.disturbance, 5.0, 0.1)
    assert still.recovery_s is None  # over the band when its window ended


def test_a_batch_and_image_modes_loop_agree_with_a_single_run_under_events():
    """(The interpreted twin under events: tests/test_interpret.py.)"""
    p = _with(SEQUENCE, **{"scenario.duration_s": 4.0})
    alone = _run(p)
    together = run_batch([p, load_builtin("paper-simulation", {"scenario.duration_s": 4.0})])
    assert together.metrics[0] == alone.metrics
    img = _with(SEQUENCE, **{"scenario.duration_s": 4.0, "camera.measure": "image"})
    sim = Simulation(img)
    sim._m.loops[0] = FrameLoop(img, ExactProjection(img))
    got = sim.run()
    scale = np.max(np.abs(alone.trace.data), axis=0)
    assert (np.abs(got.trace.data[:, :18] - alone.trace.data) <= 1e-9 * scale).all()
    for a, b in zip(got.metrics.events, alone.metrics.events):
        assert a.peak_px == pytest.approx(b.peak_px, rel=1e-9)
        assert a.iae_px_s == pytest.approx(b.iae_px_s, rel=1e-9)
        assert (a.recovery_s is None) == (b.recovery_s is None)


@pytest.mark.parametrize("event,rule", [
    ({"kind": "shove"}, "kind"),
    ({"kind": "dropout", "t0_s": 99.0}, "is not inside the run"),
    ({"kind": "dropout", "t0_s": 2.0, "t1_s": 1.0}, "must be after t0_s"),
    ({"kind": "dropout", "t0_s": 1.0, "offset_px": [1.0, 0.0]}, "offset_px: not read by a dropout"),
    ({"kind": "input", "t0_s": 1.0, "shape": "ramp"}, "a ramp input needs t1_s"),
    ({"kind": "plant_gain", "t0_s": 1.0, "factor": 0.0}, "factor must not be 0"),
])
def test_a_bad_event_is_one_problem_naming_it(event, rule):
    with pytest.raises(PresetError) as err:
        _with([event], **{"scenario.duration_s": 5.0})
    assert len(err.value.problems) == 1 and rule in err.value.problems[0]
    assert "disturbance" in err.value.problems[0]


def test_events_out_of_order_or_too_many_are_refused():
    with pytest.raises(PresetError, match="in the order they start"):
        _with([{"kind": "dropout", "t0_s": 2.0}, {"kind": "dropout", "t0_s": 1.0}])
    with pytest.raises(PresetError, match="disturbance"):
        _with([{"kind": "dropout", "t0_s": float(i)} for i in range(9)])


@pytest.mark.parametrize("kind", ["adrc", "ladrc"])
def test_the_observer_estimates_the_true_total_disturbance(kind):
    """The trace's disturbance estimate (the ADRC's z3, the LADRC's z2) follows f = dp/dt - gain u
    computed from the true motion, through the events (outside the first second after each
    event's start, while the observer converges on the jump). Without image noise: the observer
    passes the noise on (the LADRC's z2 by about 9 px/s), which is not what is checked here."""
    from handeye_core.metrics import disturbance_gains, total_disturbance

    p = load_builtin("disturbances", {"controller.kind": kind, "noise.sigma_px": 0.0})
    tr = _run(p).trace
    gains = disturbance_gains(p.controller)
    for axis, gain in zip("xy", gains):
        tm, f = total_disturbance(tr["t"], tr[f"p_{axis}"], tr[f"u_{axis}"], gain)
        z = np.interp(tm, tr["t"], tr[f"z3_{axis}"])
        late = tm > 2.0  # after the catch-up transient
        for d in p.disturbance:
            late &= ~((tm >= d.t0_s - 0.05) & (tm < d.t0_s + 1.0))  # f is a 20 ms mean
        r = np.corrcoef(f[late], z[late])[0, 1]
        assert r > 0.9, (axis, r)
        assert np.sqrt(np.mean((f[late] - z[late]) ** 2)) < 0.5 * np.std(f[late]) + 5.0
    assert disturbance_gains(load_builtin("ibvs-circle").controller) is None
