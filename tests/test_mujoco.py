"""The dynamic UR5 in MuJoCo (ur5_mjcf.py, mujoco_plant.py, mujoco_loop.py).

References: arm.py's forward kinematics (an independent implementation of the DH chain, itself
checked against the published table in test_arm.py), MuJoCo's own compiled model data, and the
kinematic arm plant run through the compiled kernel. Skipped, saying why, without MuJoCo.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from handeye_core.arm import Arm
from handeye_core.batch import run_batch
from handeye_core.camera import Camera
from handeye_core.errors import PresetError
from handeye_core.params import Preset
from handeye_core.sim import Simulation

mujoco = pytest.importorskip("mujoco", reason="MuJoCo is not installed (the mujoco extra)")

from handeye_core import kernel as K  # noqa: E402
from handeye_core.ur5_mjcf import ARMATURE_KG_M2, JOINT_DAMPING, LINK_MASS_KG, mjcf  # noqa: E402

# A 20 ms camera (the frame holds 20 MuJoCo steps of 1 ms), a 10 s circle task on the UR5.
BASE = {"robot": {"kinematics": "arm"}, "camera": {"frame_period_s": 0.02},
        "scenario": {"duration_s": 10.0}}
IDEAL = {"servo_bandwidth_hz": 1000.0, "servo_delay_s": 0.0, "timestep_s": 0.001}
#: How far (px) the loop with an ideal servo may stray from the kinematic arm's over the run:
#: the servo still needs a few 1 ms steps to reach a new target (kv finite), and the joint
#: damping, armature and coupling act on that residue.
IDEAL_TOL_PX = 0.5


def preset(kinematics: str = "mujoco", **mj) -> Preset:
    d = {k: dict(v) for k, v in BASE.items()}
    d["robot"]["kinematics"] = kinematics
    return Preset.model_validate({**d, "mujoco": {**IDEAL, **mj}})


def model(p: Preset):
    return mujoco.MjModel.from_xml_string(mjcf(p))


# -- the generated model ------------------------------------------------------------------------
@pytest.mark.parametrize("rpy", [(0.0, 0.0, 0.0), (10.0, -20.0, 30.0)])
def test_model_fk_equals_arm_fk(rpy):
    p = Preset.model_validate({"arm": {"base_rpy_deg": rpy, "base_position_mm": (-450, 30, 80)}})
    m = model(p)
    d = mujoco.MjData(m)
    arm = Arm.from_params(p.arm)
    flange = m.site("flange").id
    rng = np.random.default_rng(7)
    for _ in range(100):
        q = rng.uniform(-2 * math.pi, 2 * math.pi, 6)
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        frames = arm.frames_world_mm(q)
        assert np.abs(1000.0 * d.site_xpos[flange] - frames[6, :3, 3]).max() < 1e-6  # mm
        assert np.abs(d.site_xmat[flange].reshape(3, 3) - frames[6, :3, :3]).max() < 1e-9
        for i in range(6):  # body i+1 sits at DH frame i, its joint's axis is that frame's z
            body = m.body(f"link{i + 1}").id
            assert np.abs(1000.0 * d.xpos[body] - frames[i, :3, 3]).max() < 1e-6
            assert np.abs(d.xaxis[i] - frames[i, :3, 2]).max() < 1e-9


def test_model_dynamics_as_stated():
    m = model(Preset())
    assert m.nq == m.nv == m.nu == 6
    np.testing.assert_array_equal(m.body_mass[1:], LINK_MASS_KG)
    np.testing.assert_array_equal(m.dof_damping, JOINT_DAMPING)
    np.testing.assert_array_equal(m.dof_armature, ARMATURE_KG_M2)
    assert (m.jnt_limited == 1).all() and np.allclose(m.jnt_range, [-2 * math.pi, 2 * math.pi])
    # MuJoCo accepted every inertia (it refuses ones that break the triangle inequality)
    assert (m.body_inertia[1:] > 0).all()


# -- the plant kind -----------------------------------------------------------------------------
def test_ideal_servo_matches_the_kinematic_arm():
    kin = Simulation(preset("arm")).run()
    dyn = Simulation(preset("mujoco")).run()
    assert kin.metrics.status == dyn.metrics.status == "finished"
    a, b = kin.trace.data, dyn.trace.data
    assert a.shape[0] == b.shape[0]
    assert np.abs(b[:, 1:3]).max() > 50.0  # the run moved the hand across the image
    assert np.abs(a[:, 1:3] - b[:, 1:3]).max() < IDEAL_TOL_PX


def test_a_slow_late_servo_is_not_the_kinematic_arm():
    """The servo's bandwidth and delay reach the loop (the equivalence above is not vacuous)."""
    kin = Simulation(preset("arm")).run().trace.data
    slow = Simulation(preset("mujoco", servo_bandwidth_hz=5.0, servo_delay_s=0.04)).run()
    assert np.abs(slow.trace.data[:, 1:3] - kin[:len(slow.trace.data), 1:3]).max() > 5.0


def test_same_preset_same_trajectory_and_batch_equals_single():
    p = preset("mujoco", servo_bandwidth_hz=20.0, servo_delay_s=0.01)
    one = Simulation(p).run()
    again = Simulation(p).run()
    np.testing.assert_array_equal(one.trace.data, again.trace.data)
    batch = run_batch([preset("arm"), p], record=[1])
    np.testing.assert_array_equal(batch.traces[1].data, one.trace.data)
    assert batch.metrics[1] == one.metrics


def test_servo_delay_is_whole_steps_of_the_command():
    """A delayed servo sees the same targets later: its arm starts moving that much later."""
    p0, p1 = preset("mujoco"), preset("mujoco", servo_delay_s=0.01)
    w0 = Simulation(p0).run().trace.data[:, 9:12]
    w1 = Simulation(p1).run().trace.data[:, 9:12]
    np.testing.assert_array_equal(w0[:1], w1[:1])
    assert not np.array_equal(w0[1:5], w1[1:5])


# -- bad input ----------------------------------------------------------------------------------
@pytest.mark.parametrize("mj, why", [
    ({"servo_bandwidth_hz": 0.5}, "servo_bandwidth_hz"),
    ({"servo_delay_s": 0.2}, "servo_delay_s"),
    ({"servo_delay_s": 0.0015}, "whole multiple"),
    ({"timestep_s": 0.003}, "does not divide"),
])
def test_bad_servo_settings_are_refused(mj, why):
    from handeye_core.presets import preset_from_dict

    with pytest.raises(PresetError) as exc:
        preset_from_dict({**BASE, "robot": {"kinematics": "mujoco"}, "mujoco": mj})
    assert why in str(exc.value)
    assert all("\n" not in line for line in exc.value.problems)


def test_an_unstable_model_stops_the_run_as_diverged():
    sim = Simulation(preset("mujoco"))
    sim.advance(5)
    loop = sim._m.loops[0]
    loop.plant.data.qvel[2] = math.nan  # what a blown-up integration leaves
    sim.advance(5)
    m = sim.metrics()
    assert m.status == "diverged" and "unstable" in m.diverge_reason
    assert sim._m.s[0, K.S_REASON] == 3


# -- the rendered camera ------------------------------------------------------------------------
def _renderer_or_skip() -> None:
    from handeye_core.mujoco_plant import renderer_problem

    problem = renderer_problem()
    if problem is not None:
        pytest.skip(problem)


#: How far (px) the detector's centroid of MuJoCo's rendering may be from the exact projection of
#: the flange: the sphere is shaded by the lights (its lit side weighs more in the moments) and
#: its outline is an ellipse whose centre is not the centre's projection off the optical axis.
RENDER_TOL_PX = 0.6


def test_rendered_camera_finds_the_marker_where_the_camera_model_projects_it():
    _renderer_or_skip()
    p = Preset.model_validate({
        **BASE, "robot": {"kinematics": "arm"}, "scenario": {"duration_s": 1.0},
        "camera": {"frame_period_s": 0.02, "measure": "mujoco"}, "noise": {"sigma_px": 0.0}})
    run = Simulation(p).run()
    rows = run.trace.data
    assert run.metrics.status == "finished" and run.metrics.lost_frames == 0
    assert np.abs(rows[:, 1:3] - rows[0, 1:3]).max() > 20.0  # the marker moved in the image
    # no noise, no delay: the measurement is the detection; p the camera model's projection
    assert np.abs(rows[:, 3:5] - rows[:, 1:3]).max() < RENDER_TOL_PX


def test_rendered_dynamic_arm_runs_and_shows_its_frame():
    _renderer_or_skip()
    p = Preset.model_validate({
        **BASE, "robot": {"kinematics": "mujoco"}, "mujoco": {"servo_bandwidth_hz": 20.0},
        "camera": {"frame_period_s": 0.02, "measure": "mujoco"}, "scenario": {"duration_s": 0.2}})
    sim = Simulation(p)
    sim.run()
    img, det = sim.camera_frame()
    assert img.shape == tuple(reversed(p.camera.image_size_px)) and img.dtype == np.uint8
    assert det is not None


def test_no_renderer_is_one_line_and_exit_2(tmp_path):
    import os
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items()
           if k not in ("MUJOCO_GL", "DISPLAY", "WAYLAND_DISPLAY", "PYOPENGL_PLATFORM")}
    env["MUJOCO_GL"] = "glfw"  # a window system's GL, and no display to open it on
    out = subprocess.run(
        [sys.executable, "-m", "app.cli", "run", "paper-simulation", "--duration", "0.1",
         "--set", "robot.kinematics=mujoco", "--set", "camera.measure=mujoco",
         "--set", "camera.frame_period_s=0.02"],
        env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "MUJOCO_GL" in lines[0], out.stderr


def _look_at(centre: np.ndarray, point: np.ndarray) -> np.ndarray:
    """World -> camera rotation of a camera at centre whose optical axis (z) points at point."""
    z = (point - centre) / np.linalg.norm(point - centre)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    return np.vstack([x, np.cross(z, x), z])


def _segment_line_distance(a: np.ndarray, b: np.ndarray, c: np.ndarray, w: np.ndarray) -> float:
    """Least distance between segment ab and segment cw (sampled finely, mm)."""
    s = np.linspace(0.0, 1.0, 401)
    p = a + s[:, None] * (b - a)
    q = c + s[:, None] * (w - c)
    return float(np.min(np.linalg.norm(p[:, None, :] - q[None, :, :], axis=2)))


def test_the_arm_hiding_the_marker_gives_lost_frames_and_the_law_the_last_measurement():
    """A camera bump puts the camera behind the upper arm, looking at the marker through it: the
    rendered frames have no marker (lost, counted), the law is given the last measurement, and
    the run goes on (camera.max_lost_frames allows it). The occlusion is checked by geometry:
    the line of sight passes the upper arm's axis closer than its capsule's radius less the
    marker's."""
    from scipy.spatial.transform import Rotation

    from handeye_core.events import camera_of
    from handeye_core.ur5_mjcf import LINK_RADIUS_M

    _renderer_or_skip()
    base = {**BASE, "robot": {"kinematics": "arm", "start_px": (2.0, 0.0)},
            "camera": {"frame_period_s": 0.02, "measure": "mujoco", "max_lost_frames": 1000},
            "scenario": {"duration_s": 1.0, "circle": {"radius_px": 2.0}},
            "noise": {"sigma_px": 0.0}}
    p = Preset.model_validate(base)
    sim = Simulation(p)
    w0 = sim._m.s[0, K.S_W:K.S_W + 3].copy()
    q0 = sim._m.s[0, K.S_Q:K.S_Q + 6].copy()
    frames = Arm.from_params(p.arm).frames_world_mm(q0)
    shoulder, elbow = frames[1, :3, 3], frames[2, :3, 3]  # link2's capsule: the upper arm
    mid = (shoulder + elbow) / 2
    cam = Camera.from_params(p.camera)
    dist = float(np.linalg.norm(cam.centre_mm - w0))
    centre = w0 + dist * (mid - w0) / np.linalg.norm(mid - w0)
    R_new = _look_at(centre, w0)
    turn = cam.R @ R_new.T  # events.pose_after: R_new = turn.T @ R, turn = Rx Ry Rz
    rotation = Rotation.from_matrix(turn).as_euler("XYZ", degrees=True)
    bump = {"kind": "camera_bump", "t0_s": 0.4, "rotation_deg": tuple(rotation),
            "translation_mm": tuple(centre - cam.centre_mm)}
    p = Preset.model_validate({**base, "disturbance": [bump]})
    moved = camera_of(p, 0.5)
    np.testing.assert_allclose(moved.R, R_new, atol=1e-9)
    np.testing.assert_allclose(moved.centre_mm, centre, atol=1e-6)
    run = Simulation(p).run()
    rows = run.trace.data
    lost = rows[:, -1]
    after = rows[:, 0] >= 0.4 - 1e-9
    assert run.metrics.status == "finished"
    assert lost[~after].max() == 0.0  # seen from the nominal camera
    assert lost[after].min() == 1.0  # hidden behind the upper arm on every frame after the bump
    assert run.metrics.lost_frames == int(after.sum())
    held = rows[np.flatnonzero(~after)[-1], 3:5]
    np.testing.assert_array_equal(rows[after, 3:5], np.broadcast_to(held, (after.sum(), 2)))
    # the geometry: every frame's line of sight passes through the upper arm's capsule
    arm = Arm.from_params(p.arm)
    for w in rows[after, 9:12][::10]:
        q = arm.solve(w, q0)[0]
        f = arm.frames_world_mm(q)
        gap = _segment_line_distance(f[1, :3, 3], f[2, :3, 3], centre, w)
        assert gap < 1000.0 * LINK_RADIUS_M[1] - p.marker.size_mm / 2


# -- the batch engine's jobs, in-process and on Dask ----------------------------------------------
MJ_SETS = ["--set", "robot.kinematics=mujoco", "--set", "camera.frame_period_s=0.02",
           "--set", "mujoco.servo_delay_s=0.02", "--set", "metrics.settle_s=1"]


@pytest.mark.parametrize("job", ["study", "sweep", "tune"])
def test_a_study_sweep_and_tune_of_the_dynamic_arm_on_a_local_cluster_equal_in_process(
        tmp_path, job):
    """The dynamic arm is a member of the batch engine like any other: the CLI's study, sweep
    and tune give the same output on a Dask LocalCluster (--workers 2) as in this process."""
    pytest.importorskip("distributed")
    import tomllib

    from app.cli.main import main

    args = {
        "study": ["study", "robustness", "paper-simulation", "--yaw", "-10:10:2", "--pitch",
                  "0:0:1", "--duration", "2"],
        "sweep": ["sweep", "paper-simulation", "--grid", "controller.*.k0=40:80:2",
                  "--set", "scenario.duration_s=2"],
        "tune": ["tune", "paper-simulation", "--gains", "controller.*.k0", "--generations", "1",
                 "--budget-s", "600", "--seeds", "1", "--duration", "6", "--popsize", "3",
                 "--write-unchanged"],
    }[job] + MJ_SETS
    out = {"study": "study", "sweep": "sweep.csv", "tune": "tuned.toml"}[job]
    here, there = tmp_path / "here", tmp_path / "there"
    here.mkdir()
    there.mkdir()
    assert main([*args, "--out", str(here / out)]) == 0
    assert main([*args, "--out", str(there / out), "--workers", "2", "--chunk-size", "1"]) == 0
    if job == "study":
        a = (here / out / "robustness.csv").read_text()
        assert a == (there / out / "robustness.csv").read_text()
        assert a.count("\n") == 3 and ",finished," in a  # header, two poses, runs that ran
    elif job == "sweep":
        assert (here / out).read_bytes() == (there / out).read_bytes()
    else:
        def tuned(path):
            data = tomllib.loads(path.read_text())
            meta = data["meta"].pop("tuned")
            for volatile in ("elapsed_s", "stopped", "budget_s"):
                meta.pop(volatile)
            return data, meta

        assert tuned(here / out) == tuned(there / out)
        assert tomllib.loads((here / out).read_text())["robot"]["kinematics"] == "mujoco"
