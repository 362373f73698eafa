"""The closed loop: determinism, step order, frame period, delay, lag, limits, divergence, live changes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from handeye_core.params import Preset
from handeye_core.presets import load_builtin
from handeye_core.camera import Camera
from handeye_core.plant import Plant
from handeye_core.sim import DIVERGED, FINISHED, REACHED, Simulation
from handeye_core.trace import COLUMNS
from helpers import preset_with


def _short(p: Preset, seconds: float = 5.0, **sections) -> Preset:
    return preset_with(p, scenario={"duration_s": seconds}, **sections)


def test_same_preset_and_seed_same_trace_bit_for_bit(paper):
    p = _short(paper)
    a, b = Simulation(p).run().trace.data, Simulation(p).run().trace.data
    assert np.array_equal(a, b)
    c = Simulation(preset_with(p, noise={"seed": 1})).run().trace.data
    assert not np.array_equal(a, c)


def test_trace_rows_and_step_order(paper):
    p = _short(paper, 1.0)
    tr = Simulation(p).run().trace
    assert len(tr) == 1000
    np.testing.assert_allclose(np.diff(tr["t"]), 0.001)
    # row k: p is the camera's view of the hand position recorded in the same row
    from handeye_core.camera import Camera
    cam = Camera.from_params(p.camera)
    W = np.column_stack([tr["w_x"], tr["w_y"], tr["w_z"]])
    np.testing.assert_allclose(cam.project(W), np.column_stack([tr["p_x"], tr["p_y"]]), atol=1e-9)
    # the hand starts at the image origin and the target at (0, 150) (paper 4.1)
    assert (tr["p_x"][0], tr["p_y"][0]) == pytest.approx((0.0, 0.0), abs=1e-9)
    assert (tr["p_ref_x"][0], tr["p_ref_y"][0]) == pytest.approx((0.0, 150.0))
    # point kinematics: W integrates u on the mapped axes (x controller -> robot y, y -> z)
    np.testing.assert_allclose(np.diff(tr["w_y"]), tr["u_x"][:-1] * 0.001, atol=1e-12)
    np.testing.assert_allclose(np.diff(tr["w_z"]), tr["u_y"][:-1] * 0.001, atol=1e-12)
    np.testing.assert_allclose(np.diff(tr["w_x"]), 0.0, atol=1e-12)


def test_measurement_is_truth_plus_clipped_noise(paper):
    tr = Simulation(_short(paper)).run().trace
    n = np.column_stack([tr["pm_x"] - tr["p_x"], tr["pm_y"] - tr["p_y"]])
    assert np.abs(n).max() <= 5.0 + 1e-9
    assert 1.4 < n.std() < 1.8


def test_delay_hands_the_controller_an_old_frame(paper):
    d = 3
    tr = Simulation(_short(paper, 1.0, noise={"sigma_px": 0.0}, camera={"delay_frames": d})).run().trace
    np.testing.assert_array_equal(tr["pm_x"][d:], tr["p_x"][:-d])
    np.testing.assert_array_equal(tr["pm_x"][:d], tr["p_x"][0])


def test_changing_the_delay_live_never_hands_over_a_stale_frame(paper):
    base = _short(paper, 2.0, noise={"sigma_px": 0.0})
    sim = Simulation(preset_with(base, camera={"delay_frames": 3}))
    for _ in range(100):
        sim.step()
    sim.set_params(base)  # delay off for a while
    for _ in range(300):
        sim.step()
    sim.set_params(preset_with(base, camera={"delay_frames": 2}))
    rows = [sim.step() for _ in range(10)]
    tr_p = [r[1] for r in rows]
    tr_pm = [r[3] for r in rows]
    # the line refills from the frame the delay came on: the first measurements hold that frame,
    # then each is the frame two steps older; never one from before the change
    assert tr_pm[0] == tr_p[0] and tr_pm[1] == tr_p[0] and tr_pm[2] == tr_p[0]
    assert tr_pm[3:] == tr_p[1:-2]


def test_frame_period_holds_u_between_frames(paper):
    p = _short(paper, 2.0, camera={"frame_period_s": 0.02})
    tr = Simulation(p).run().trace
    np.testing.assert_allclose(np.diff(tr["t"]), 0.02)
    # the hand moves by exactly u * frame period on its axis between two frames
    np.testing.assert_allclose(np.diff(tr["w_y"]), tr["u_x"][:-1] * 0.02, atol=1e-9)


def test_velocity_lag_is_first_order(paper):
    tau = 0.5
    p = _short(paper, 3.0, robot={"lag_tau_s": tau}, noise={"sigma_px": 0.0})
    plant = Plant(p.robot, p.arm, p.sim.dt_s, np.zeros(3))  # the kernel's hand motion
    # hold a constant command for 0.5 s: v(t) = u (1 - exp(-t / tau))
    plant.advance(100.0, 0.0, 500)
    assert plant.v[1] == pytest.approx(100.0 * (1 - math.exp(-1.0)), rel=1e-9)


def test_speed_limit(paper):
    p = _short(paper, 2.0, robot={"speed_limit_mm_s": 50.0})
    tr = Simulation(p).run().trace
    W = np.column_stack([tr["w_x"], tr["w_y"], tr["w_z"]])
    speed = np.linalg.norm(np.diff(W, axis=0), axis=1) / 0.001
    assert speed.max() <= 50.0 + 1e-9
    assert speed.max() > 49.0  # the limit is actually hit on the paper's start


def test_wrong_sign_jacobian_diverges_and_is_reported(paper):
    p = preset_with(paper, controller__x={"j_hat": -0.9}, controller__y={"j_hat": -0.9})
    result = Simulation(p).run()
    m = result.metrics
    assert result.trace is not None and m.status == DIVERGED and m.diverged
    assert 0 < m.diverged_at_s < p.scenario.duration_s
    assert m.steady_rms_px == (None, None) and "bound" in m.diverge_reason
    assert np.isfinite(result.trace.data).all()


def test_nan_never_escapes_as_a_metric(paper):
    # Gains that make the Euler step explode within a few steps (h b1 = 1000 on a linear ESO).
    p = preset_with(paper, controller__x={"b1": 1e6, "alpha1": 1.0, "b2": 1e6, "alpha2": 1.0},
                    scenario={"duration_s": 2.0})
    m = Simulation(p).run().metrics
    assert m.status == DIVERGED
    assert all(v is None for v in (*m.steady_rms_px, *m.effort_rms_mm_s, m.catch_up_s))


def test_hand_behind_camera_is_divergence(paper):
    p = preset_with(paper, robot={"start_depth_mm": 5.0, "speed_limit_mm_s": 0.0},
                    camera={"translation_mm": (40.0, 10.0, 1500.0)})
    sim = Simulation(p)
    cam = Camera.from_params(p.camera)
    sim.place_hand(cam.centre_mm - 10 * cam.R[2])  # 10 mm behind the lens
    sim.step()
    assert sim.status == DIVERGED and "in front of the camera" in sim.reason


def test_set_params_continues_from_the_current_state(paper):
    p = _short(paper, 4.0)
    sim = Simulation(p)
    for _ in range(1000):
        sim.step()
    z_before, t_before = sim.controller_state(), sim.t
    sim.set_params(preset_with(p, controller__x={"k0": 120.0}))
    assert sim.t == t_before and sim.controller_state() == z_before
    row = sim.step()
    assert row[0] == pytest.approx(t_before)
    # the next command is the new NLSEF gain on the same error
    assert sim.preset.controller.x.k0 == 120.0
    # a run that changes nothing at step 1000 equals the straight run (set_params keeps state)
    a = Simulation(p)
    b = Simulation(p)
    for _ in range(1000):
        a.step()
        b.step()
    b.set_params(p)
    ra, rb = a.run(), b.run()
    assert np.array_equal(ra.trace.data, rb.trace.data)


def test_live_frame_period_change_keeps_time_running(paper):
    sim = Simulation(_short(paper, 3.0))
    for _ in range(500):
        sim.step()
    sim.set_params(_short(paper, 3.0, camera={"frame_period_s": 0.01}))
    sim.step()
    assert sim.t == pytest.approx(0.51)
    assert sim.run().metrics.status == FINISHED


def test_arm_kinematics_follows_the_point_run_where_reachable(paper):
    point = _short(paper, 3.0, noise={"sigma_px": 0.0})
    arm = preset_with(point, robot={"kinematics": "arm"})
    a, b = Simulation(point).run(), Simulation(arm).run()
    assert b.metrics.status == FINISHED
    # the arm adds its own small tracking error (damped least squares), not a different loop
    np.testing.assert_allclose(b.trace["p_x"], a.trace["p_x"], atol=3.0)
    np.testing.assert_allclose(b.trace["p_y"], a.trace["p_y"], atol=3.0)


def test_paper_experiment_reproduces_fig5_samples():
    # Fig. 5: hand at (17, 4) at sample 0, near (71, 79) at sample 9, done at sample 16 next to
    # (200, 207) with the target at (184, 212).
    result = Simulation(load_builtin("paper-experiment")).run()
    tr, m = result.trace, result.metrics
    assert m.status == REACHED
    assert (tr["p_x"][0], tr["p_y"][0]) == pytest.approx((17, 4), abs=1e-6)
    assert math.hypot(tr["p_x"][9] - 71, tr["p_y"][9] - 79) < 20
    assert abs(len(tr) - 1 - 16) <= 1
    assert math.hypot(tr["p_x"][-1] - 200, tr["p_y"][-1] - 207) < 15


def test_a_change_applies_at_a_frame_boundary_whatever_the_chunking(paper):
    """The replay invariant: the same changes after the same frames give the same trace bit for
    bit, stepped frame by frame or by chunks of any size."""
    p = _short(paper, 3.0)
    changes = {700: preset_with(p, controller__x={"k0": 90.0}, camera={"delay_frames": 2}),
               1500: preset_with(p, controller={"kind": "ibvs"}, robot={"lag_tau_s": 0.1})}

    def replay(chunk: int) -> np.ndarray:
        sim = Simulation(p)
        while sim.status == "running":
            nxt = min([f for f in changes if f > sim.frame] + [10**9])
            sim.advance(min(chunk, nxt - sim.frame))
            if sim.frame in changes:
                sim.set_params(changes[sim.frame])
        return sim.trace().data

    one = replay(1)
    assert len(one) == 3000
    np.testing.assert_array_equal(one, replay(257))
    np.testing.assert_array_equal(one, replay(4096))


def _circle_target(c, t: np.ndarray) -> np.ndarray:
    """Paper eq. 14, written here: centre + radius (sin(w t + phase), cos(w t + phase))."""
    a = c.rate_rad_s * t + c.phase_rad
    return np.stack([c.centre_px[0] + c.radius_px * np.sin(a),
                     c.centre_px[1] + c.radius_px * np.cos(a)], axis=1)


def _square_target(q, t: np.ndarray) -> np.ndarray:
    """The square, written here: clockwise on screen from its top-left corner at constant speed."""
    h = q.side_px / 2.0
    corners = np.array([(-h, -h), (h, -h), (h, h), (-h, h), (-h, -h)]) + q.centre_px
    u = (q.speed_px_s * t) % (4.0 * q.side_px) / q.side_px
    k = np.minimum(np.floor(u).astype(int), 3)
    return corners[k] + (u - k)[:, None] * (corners[k + 1] - corners[k])


@pytest.mark.parametrize("change", ["radius", "circle to square", "circle to steps"])
def test_a_live_scenario_change_applies_at_the_next_frame_and_keeps_the_state(paper, change):
    """The target follows the new scenario from the next frame at the running t (not from
    t = 0); the hand and the controller carry on: the rows before are the straight run's, and
    the hand in the first new row is where the straight run had it."""
    p = _short(paper, 3.0)
    k = 1200  # frames before the change (t = 1.2 s)
    new = {"radius": preset_with(p, scenario={"circle": {"radius_px": 90.0, "phase_rad": 0.4}}),
           "circle to square": preset_with(p, scenario={"kind": "square"}),
           "circle to steps": preset_with(p, scenario={"kind": "steps", "steps": {
               "reach_px": 0.0, "waypoints": [{"t_s": 0.0, "x_px": 50.0, "y_px": -40.0},
                                              {"t_s": 2.0, "x_px": -30.0, "y_px": 60.0}]}})}[change]
    straight, live = Simulation(p), Simulation(p)
    straight.run()
    live.advance(k)
    live.set_params(new)
    live.run()
    a, b = straight.trace().data, live.trace().data
    col = {name: i for i, name in enumerate(COLUMNS)}
    ref, hand = [col["p_ref_x"], col["p_ref_y"]], [col["w_x"], col["w_y"], col["w_z"]]
    assert np.array_equal(a[:k], b[:k])
    assert b[k, col["t"]] == a[k, col["t"]]  # time runs on
    assert np.array_equal(b[k, hand], a[k, hand])  # the hand carries on from where it was
    t = b[k:, col["t"]]
    sc = new.scenario
    if sc.kind == "circle":
        want = _circle_target(sc.circle, t)
    elif sc.kind == "square":
        want = _square_target(sc.square, t)
    else:
        want = np.where((t < 2.0)[:, None], [50.0, -40.0], [-30.0, 60.0])
    np.testing.assert_allclose(b[k:, ref], want, rtol=0, atol=1e-9)
    assert b[-1, col["t"]] == pytest.approx(a[-1, col["t"]])  # ran to the end, not restarted
    # the ESO's estimate of the image position (z2) comes from its own state and the
    # measurement, not from the target: kept, it is the straight run's in the first new row
    assert p.controller.substeps == 1
    np.testing.assert_array_equal(b[k, [col["z2_x"], col["z2_y"]]], a[k, [col["z2_x"], col["z2_y"]]])
