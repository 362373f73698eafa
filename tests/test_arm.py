"""Tests of handeye_core.arm against independent references.

References used: published UR5 flange positions, a DH chain written out here from elementary
rotations/translations, hand-written base rotation matrices, central finite differences, and
analytic properties (orthonormality, the damped-least-squares norm bound). Nothing is compared
with numbers the module itself produced earlier.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from handeye_core import arm

HOME = np.array([0.0, -math.pi / 2, math.pi / 2, -math.pi / 2, -math.pi / 2, 0.0])

# --- independent references ---------------------------------------------------------------------

# Published UR5 standard DH table (Universal Robots, "DH parameters for calculations of kinematics
# and dynamics"), typed in again here rather than imported.
A_REF = [0.0, -0.425, -0.39225, 0.0, 0.0, 0.0]
D_REF = [0.089159, 0.0, 0.0, 0.10915, 0.09465, 0.0823]
ALPHA_REF = [math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0]


def rot_x(t: float) -> np.ndarray:
    c, s = math.cos(t), math.sin(t)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(t: float) -> np.ndarray:
    c, s = math.cos(t), math.sin(t)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(t: float) -> np.ndarray:
    c, s = math.cos(t), math.sin(t)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def homog(R: np.ndarray | None = None, p: tuple[float, ...] = (0.0, 0.0, 0.0)) -> np.ndarray:
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = R
    T[:3, 3] = p
    return T


def ref_frames(q: np.ndarray) -> list[np.ndarray]:
    """Standard DH chain as the literal product Rz(theta) Tz(d) Tx(a) Rx(alpha) per link."""
    frames = [np.eye(4)]
    for qi, a, d, al in zip(q, A_REF, D_REF, ALPHA_REF):
        A = homog(rot_z(qi)) @ homog(p=(0.0, 0.0, d)) @ homog(p=(a, 0.0, 0.0)) @ homog(rot_x(al))
        frames.append(frames[-1] @ A)
    return frames


def ref_fk(q: np.ndarray) -> np.ndarray:
    return ref_frames(q)[-1]


def random_qs(n: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-math.pi, math.pi, size=(n, 6))


def well_conditioned_qs(n: int, seed: int, min_sv_mm: float = 250.0) -> list[np.ndarray]:
    """Random configurations whose world position Jacobian has all singular values >= min_sv_mm.

    (Selection only; the Jacobian itself is verified against finite differences below.)
    """
    rng = np.random.default_rng(seed)
    robot = arm.Arm()
    out: list[np.ndarray] = []
    while len(out) < n:
        q = rng.uniform(-math.pi, math.pi, 6)
        if np.linalg.svd(robot.position_jacobian_mm(q), compute_uv=False).min() >= min_sv_mm:
            out.append(q)
    return out


def cosine(a: np.ndarray, b: np.ndarray) -> float:
    return float(a @ b / (np.linalg.norm(a) * np.linalg.norm(b)))


# --- constants ----------------------------------------------------------------------------------


def test_constants_match_published_table() -> None:
    np.testing.assert_array_equal(arm.UR5_A_M, A_REF)
    np.testing.assert_array_equal(arm.UR5_D_M, D_REF)
    np.testing.assert_array_equal(arm.UR5_ALPHA_RAD, ALPHA_REF)
    assert arm.JOINT_LIMITS_RAD.shape == (6, 2)
    np.testing.assert_array_equal(arm.JOINT_LIMITS_RAD[:, 0], -2 * math.pi)
    np.testing.assert_array_equal(arm.JOINT_LIMITS_RAD[:, 1], 2 * math.pi)


# --- forward kinematics -------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("q", "published_m"),
    [
        (np.zeros(6), (-0.81725, -0.19145, -0.005491)),
        (HOME, (-0.4869, -0.10915, 0.431859)),
    ],
    ids=["zero", "home"],
)
def test_fk_published_flange_positions(q: np.ndarray, published_m: tuple[float, ...]) -> None:
    np.testing.assert_allclose(arm.fk(q)[:3, 3], published_m, rtol=0, atol=1e-5)
    # The reference chain agrees with the published numbers too (checks the reference itself).
    np.testing.assert_allclose(ref_fk(q)[:3, 3], published_m, rtol=0, atol=1e-5)


def test_fk_published_zero_pose_is_stretched_arm() -> None:
    # At q = 0 the flange is at (a2 + a3, -(d4 + d6), d1 - d5): link sums, not a computed number.
    expected = (-0.425 - 0.39225, -(0.10915 + 0.0823), 0.089159 - 0.09465)
    np.testing.assert_allclose(arm.fk(np.zeros(6))[:3, 3], expected, rtol=0, atol=1e-12)


@pytest.mark.parametrize("q", list(random_qs(8, seed=1)))
def test_fk_frames_match_reference_chain(q: np.ndarray) -> None:
    frames = arm.fk_frames(q)
    assert frames.shape == (7, 4, 4)
    for got, want in zip(frames, ref_frames(q)):
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(frames[0], np.eye(4))
    np.testing.assert_allclose(arm.fk(q), frames[6], rtol=0, atol=0)


@pytest.mark.parametrize("q", list(random_qs(8, seed=2)))
def test_fk_rotation_is_orthonormal(q: np.ndarray) -> None:
    for T in arm.fk_frames(q):
        R = T[:3, :3]
        np.testing.assert_allclose(R.T @ R, np.eye(3), rtol=0, atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)
        np.testing.assert_array_equal(T[3], [0.0, 0.0, 0.0, 1.0])


def test_bad_joint_vector_rejected() -> None:
    with pytest.raises(ValueError):
        arm.fk(np.zeros(5))
    with pytest.raises(ValueError):
        arm.fk([0, 0, 0, 0, 0, float("nan")])


# --- Jacobian -----------------------------------------------------------------------------------


@pytest.mark.parametrize("q", list(random_qs(6, seed=3)) + [np.zeros(6), HOME])
def test_jacobian_matches_finite_differences(q: np.ndarray) -> None:
    h = 1e-6
    J = arm.jacobian(q)
    assert J.shape == (6, 6)
    J_fd = np.empty((6, 6))
    for i in range(6):
        dq = np.zeros(6)
        dq[i] = h
        Tp, Tm = ref_fk(q + dq), ref_fk(q - dq)
        J_fd[:3, i] = (Tp[:3, 3] - Tm[:3, 3]) / (2 * h)
        J_fd[3:, i] = Rotation.from_matrix(Tp[:3, :3] @ Tm[:3, :3].T).as_rotvec() / (2 * h)
    np.testing.assert_allclose(J, J_fd, rtol=0, atol=1e-8)


# --- inverse kinematics -------------------------------------------------------------------------


@pytest.mark.parametrize("q", list(random_qs(20, seed=4)))
def test_ik_pose_round_trip(q: np.ndarray) -> None:
    target = ref_fk(q)
    q0 = q + np.random.default_rng(40).normal(scale=0.2, size=6)
    q_sol, ok = arm.ik_pose(target, q0)
    assert ok
    got = ref_fk(q_sol)
    np.testing.assert_allclose(got[:3, 3], target[:3, 3], rtol=0, atol=1e-6)
    angle = np.linalg.norm(Rotation.from_matrix(got[:3, :3] @ target[:3, :3].T).as_rotvec())
    assert angle < 1e-6
    assert np.all(np.abs(q_sol) <= 2 * math.pi)


@pytest.mark.parametrize("q", list(random_qs(20, seed=5)))
def test_ik_position_round_trip(q: np.ndarray) -> None:
    target = ref_fk(q)[:3, 3]
    q0 = q + np.random.default_rng(50).normal(scale=0.3, size=6)
    q_sol, ok = arm.ik_position(target, q0)
    assert ok
    np.testing.assert_allclose(ref_fk(q_sol)[:3, 3], target, rtol=0, atol=1e-6)
    assert np.all(np.abs(q_sol) <= 2 * math.pi)


def test_ik_position_from_singular_start() -> None:
    # q0 = 0 is the fully stretched (elbow-singular) arm; damping must carry it out.
    target = ref_fk(HOME)[:3, 3]
    q_sol, ok = arm.ik_position(target, np.zeros(6))
    assert ok
    np.testing.assert_allclose(ref_fk(q_sol)[:3, 3], target, rtol=0, atol=1e-6)


def test_ik_unreachable_reports_failure_and_stays_in_limits() -> None:
    q_sol, ok = arm.ik_position([3.0, 0.0, 0.0], HOME)
    assert not ok
    assert np.all(np.isfinite(q_sol))
    assert np.all(np.abs(q_sol) <= 2 * math.pi)


def test_ik_start_outside_limits_is_clipped() -> None:
    q0 = HOME.copy()
    q0[0] = 10.0  # beyond +2 pi: the IK starts from q1 = 2 pi
    # The target's base angle -2.0 rad is reached from 2 pi by going down to 2 pi - 2 = 4.28 rad,
    # inside the limits. (A target whose nearest branch lies beyond +2 pi would leave joint 1
    # pinned at the limit: clipping IK does not wrap joints by 2 pi.)
    target = ref_fk(np.array([-2.0, -1.2, 1.4, -1.0, -1.5, 0.3]))[:3, 3]
    q_sol, ok = arm.ik_position(target, q0)
    assert ok
    assert np.all(q_sol >= -2 * math.pi) and np.all(q_sol <= 2 * math.pi)
    np.testing.assert_allclose(ref_fk(q_sol)[:3, 3], target, rtol=0, atol=1e-6)


# --- the arm in the world -----------------------------------------------------------------------

BASE_MM = np.array([-450.0, -40.0, -100.0])
RPY_DEG = (15.0, -25.0, 40.0)


def base_rotation_by_hand(rpy_deg: tuple[float, float, float]) -> np.ndarray:
    """Extrinsic x-y-z (roll about world x, then pitch about world y, then yaw about world z)."""
    roll, pitch, yaw = (math.radians(a) for a in rpy_deg)
    return rot_z(yaw) @ rot_y(pitch) @ rot_x(roll)


@pytest.fixture
def placed() -> arm.Arm:
    return arm.Arm(base_position_mm=BASE_MM, base_rpy_deg=RPY_DEG)


@pytest.mark.parametrize("q", list(random_qs(6, seed=6)) + [HOME])
def test_hand_mm_in_world(placed: arm.Arm, q: np.ndarray) -> None:
    R = base_rotation_by_hand(RPY_DEG)
    expected = R @ (ref_fk(q)[:3, 3] * 1000.0) + BASE_MM
    np.testing.assert_allclose(placed.hand_mm(q), expected, rtol=0, atol=1e-9)


def test_default_arm_is_at_world_origin() -> None:
    np.testing.assert_allclose(arm.Arm().hand_mm(np.zeros(6)), [-817.25, -191.45, -5.491],
                               rtol=0, atol=1e-9)


@pytest.mark.parametrize("q", list(random_qs(4, seed=7)))
def test_frames_world_mm(placed: arm.Arm, q: np.ndarray) -> None:
    R = base_rotation_by_hand(RPY_DEG)
    frames = placed.frames_world_mm(q)
    assert frames.shape == (7, 4, 4)
    for got, ref in zip(frames, ref_frames(q)):
        np.testing.assert_allclose(got[:3, :3], R @ ref[:3, :3], rtol=0, atol=1e-12)
        np.testing.assert_allclose(got[:3, 3], R @ ref[:3, 3] * 1000.0 + BASE_MM, rtol=0, atol=1e-9)
        np.testing.assert_array_equal(got[3], [0.0, 0.0, 0.0, 1.0])
    np.testing.assert_allclose(frames[0][:3, 3], BASE_MM, rtol=0, atol=1e-12)


@pytest.mark.parametrize("q", list(random_qs(6, seed=8)) + [np.zeros(6)])
def test_position_jacobian_mm_matches_finite_differences(placed: arm.Arm, q: np.ndarray) -> None:
    R = base_rotation_by_hand(RPY_DEG)
    h = 1e-6
    J_fd = np.empty((3, 6))
    for i in range(6):
        dq = np.zeros(6)
        dq[i] = h
        pp = R @ ref_fk(q + dq)[:3, 3] * 1000.0 + BASE_MM
        pm = R @ ref_fk(q - dq)[:3, 3] * 1000.0 + BASE_MM
        J_fd[:, i] = (pp - pm) / (2 * h)
    J = placed.position_jacobian_mm(q)
    assert J.shape == (3, 6)
    np.testing.assert_allclose(J, J_fd, rtol=0, atol=1e-5)


def test_solve_round_trip_in_world(placed: arm.Arm) -> None:
    R = base_rotation_by_hand(RPY_DEG)
    for q in random_qs(10, seed=9):
        target = R @ ref_fk(q)[:3, 3] * 1000.0 + BASE_MM
        q_sol, ok = placed.solve(target, q + 0.2)
        assert ok
        np.testing.assert_allclose(R @ ref_fk(q_sol)[:3, 3] * 1000.0 + BASE_MM, target,
                                   rtol=0, atol=1e-3)


def test_reach(placed: arm.Arm) -> None:
    assert 750.0 <= placed.reach_mm < 850.0
    R = base_rotation_by_hand(RPY_DEG)
    shoulder = R @ np.array([0.0, 0.0, 89.159]) + BASE_MM
    far = shoulder + R @ np.array([0.6, 0.6, 0.53]) * 1000.0  # ~ 1 m from the shoulder
    assert not placed.reachable(far)
    # Beside the base, at about arm's length: reachable and solvable.
    near = shoulder + R @ np.array([400.0, 300.0, 100.0])
    assert placed.reachable(near)
    assert placed.solve(near, HOME)[1]
    # On the base z axis the flange cannot go (it stays d4 - d6 = 26.85 mm off it).
    assert not placed.reachable(shoulder + R @ np.array([0.0, 0.0, 400.0]))


def test_reachable_points_are_solved_from_home(placed: arm.Arm) -> None:
    """'reachable' is conservative: every sampled point it accepts is solved from HOME."""
    rng = np.random.default_rng(10)
    R = base_rotation_by_hand(RPY_DEG)
    shoulder = R @ np.array([0.0, 0.0, 89.159]) + BASE_MM
    accepted = 0
    while accepted < 150:
        d = rng.normal(size=3)
        p = shoulder + d / np.linalg.norm(d) * rng.uniform(0.0, 900.0)
        if not placed.reachable(p):
            continue
        accepted += 1
        q_sol, ok = placed.solve(p, HOME)
        assert ok, p
        hand = R @ ref_fk(q_sol)[:3, 3] * 1000.0 + BASE_MM
        np.testing.assert_allclose(hand, p, rtol=0, atol=1e-3)


# --- resolved-rate step -------------------------------------------------------------------------


@pytest.mark.parametrize("q", well_conditioned_qs(8, seed=11) + [HOME])
def test_rate_step_follows_commanded_velocity(placed: arm.Arm, q: np.ndarray) -> None:
    rng = np.random.default_rng(12)
    R = base_rotation_by_hand(RPY_DEG)
    for _ in range(5):
        v = rng.normal(size=3)
        v *= 100.0 / np.linalg.norm(v)  # 100 mm/s: below the joint speed limit here
        q1 = placed.rate_step(q, v, 1e-3)
        moved = R @ (ref_fk(q1)[:3, 3] - ref_fk(q)[:3, 3]) * 1000.0
        assert cosine(moved, v) > 0.999
        # Damping only shortens the step, and by little away from singularities.
        assert 0.9 * 0.1 < np.linalg.norm(moved) <= 0.1 * (1 + 1e-6)


@pytest.mark.parametrize("q", well_conditioned_qs(4, seed=13) + [HOME])
def test_rate_step_respects_joint_speed_limit(q: np.ndarray) -> None:
    limit_deg_s = 60.0
    robot = arm.Arm(base_position_mm=BASE_MM, base_rpy_deg=RPY_DEG,
                    joint_speed_limit_deg_s=limit_deg_s)
    R = base_rotation_by_hand(RPY_DEG)
    dt = 1e-3
    v = np.array([3000.0, -2000.0, 1500.0])  # far too fast for 60 deg/s
    q1 = robot.rate_step(q, v, dt)
    rates = np.abs(q1 - q) / dt
    assert rates.max() <= math.radians(limit_deg_s) * (1 + 1e-9)
    assert rates.max() == pytest.approx(math.radians(limit_deg_s), rel=1e-9)  # saturated
    # Uniform scaling keeps the direction of the hand's motion.
    moved = R @ (ref_fk(q1)[:3, 3] - ref_fk(q)[:3, 3]) * 1000.0
    assert cosine(moved, v) > 0.999


def test_rate_step_never_leaves_joint_limits() -> None:
    robot = arm.Arm(joint_speed_limit_deg_s=180.0)
    hi = 2 * math.pi
    # Joint 1 just below its upper limit; a velocity that turns the arm positively about base z
    # (v = z x p for the flange at p) drives joint 1 past the limit unless clipped.
    q = HOME.copy()
    q[0] = hi - 1e-4
    p = ref_fk(q)[:3, 3] * 1000.0
    v = np.cross([0.0, 0.0, 1.0], p)
    q1 = robot.rate_step(q, v, 0.1)
    assert q1[0] == hi
    # A long random walk stays inside the limits at every step.
    rng = np.random.default_rng(14)
    q = rng.uniform(-hi, hi, 6)
    for _ in range(2000):
        q = robot.rate_step(q, rng.normal(scale=2000.0, size=3), 0.05)
        assert np.all(q >= -hi) and np.all(q <= hi)
        assert np.all(np.isfinite(q))


def test_rate_step_closed_loop_reaches_point(placed: arm.Arm) -> None:
    R = base_rotation_by_hand(RPY_DEG)
    q = HOME.copy()
    start = R @ ref_fk(q)[:3, 3] * 1000.0 + BASE_MM
    goal = start + np.array([80.0, -60.0, 50.0])
    for _ in range(2000):  # 2 s of 1 ms steps, proportional hand-velocity command
        hand = R @ ref_fk(q)[:3, 3] * 1000.0 + BASE_MM
        q = placed.rate_step(q, 10.0 * (goal - hand), 1e-3)
    np.testing.assert_allclose(R @ ref_fk(q)[:3, 3] * 1000.0 + BASE_MM, goal, rtol=0, atol=0.1)


@pytest.mark.parametrize(
    "q",
    [
        np.zeros(6),  # fully stretched: elbow singular
        np.array([0.0, 1e-9, -1e-9, 0.0, 0.0, 0.0]),
        np.array([0.3, -1.0, 1e-12, -0.5, 1.0, 0.0]),  # elbow straight
        np.array([0.3, -1.0, 1.2, -0.5, 0.0, 0.0]),  # wrist singular (q5 = 0)
    ],
)
def test_rate_step_finite_near_singularity(q: np.ndarray) -> None:
    robot = arm.Arm(joint_speed_limit_deg_s=1e9)  # no speed limit: see the damped step itself
    lam_mm = 0.05 * 1000.0
    for v in ([-500.0, 0.0, 0.0], [0.0, -500.0, 0.0], [0.0, 0.0, 500.0], [300.0, -200.0, 100.0]):
        v = np.asarray(v)
        dt = 1e-3
        q1 = robot.rate_step(q, v, dt)
        assert np.all(np.isfinite(q1))
        # DLS bound: |J^T (J J^T + l^2 I)^-1 v| <= |v| / (2 l) for any J.
        assert np.linalg.norm(q1 - q) / dt <= np.linalg.norm(v) / (2 * lam_mm) * (1 + 1e-9)


def test_rate_step_zero_velocity_and_bad_input(placed: arm.Arm) -> None:
    np.testing.assert_array_equal(placed.rate_step(HOME, np.zeros(3), 1e-3), HOME)
    with pytest.raises(ValueError):
        placed.rate_step(HOME, [float("inf"), 0.0, 0.0], 1e-3)
    with pytest.raises(ValueError):
        placed.rate_step(HOME, [1.0, 0.0, 0.0], -1e-3)


@pytest.mark.parametrize("q5", [0.02, -0.01, 0.005])
def test_ik_pose_round_trip_near_wrist_singularity(q5: float) -> None:
    """Targets next to the wrist singularity (q5 ~ 0) still converge to 1e-6 within max_iter."""
    q = np.array([0.4, -1.1, 1.3, -0.9, q5, 0.7])
    target = ref_fk(q)
    q_sol, ok = arm.ik_pose(target, q + np.array([0.1, -0.1, 0.1, 0.15, 0.1, -0.15]))
    assert ok
    got = ref_fk(q_sol)
    np.testing.assert_allclose(got[:3, 3], target[:3, 3], rtol=0, atol=1e-6)
    assert np.linalg.norm(Rotation.from_matrix(got[:3, :3] @ target[:3, :3].T).as_rotvec()) < 1e-6
