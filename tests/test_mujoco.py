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
from handeye_core.params import Preset

mujoco = pytest.importorskip("mujoco", reason="MuJoCo is not installed (the mujoco extra)")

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
