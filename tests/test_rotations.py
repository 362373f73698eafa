"""handeye_core.rotations against scipy's Rotation, the independent oracle."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from handeye_core import rotations as rot
from handeye_core.params import EULER_SEQUENCES

RNG = np.random.default_rng(20261213)
SEQUENCES = sorted(set(EULER_SEQUENCES) | {"x", "Y", "zy", "XZ", "yxy", "ZXY", "xzx"})


@pytest.mark.parametrize("seq", SEQUENCES)
def test_from_euler_matches_scipy(seq):
    for angles in itertools.chain(RNG.uniform(-360.0, 360.0, (50, len(seq))),
                                  [[0.0] * len(seq), [90.0] * len(seq), [180.0] * len(seq)]):
        want = Rotation.from_euler(seq, angles, degrees=True).as_matrix()
        np.testing.assert_allclose(rot.from_euler(seq, angles), want, rtol=0, atol=1e-14)


@pytest.mark.parametrize("seq", ["xYz", "xx", "ZZY", "xyzx", "", "abc"])
def test_from_euler_refuses_what_scipy_refuses(seq):
    with pytest.raises(ValueError):
        Rotation.from_euler(seq, [1.0] * len(seq), degrees=True)
    with pytest.raises(ValueError, match="Euler sequence"):
        rot.from_euler(seq, [1.0] * len(seq))


def test_from_euler_wants_one_angle_per_axis():
    with pytest.raises(ValueError, match="takes 3 angles"):
        rot.from_euler("ZYX", [1.0, 2.0])


def _random_rotations(n: int) -> list[np.ndarray]:
    """Random rotations, plus the hard ones: identity, tiny angles, half turns and near them."""
    out = list(Rotation.random(n, random_state=7).as_matrix())
    axes = RNG.normal(size=(12, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    for axis, angle in itertools.product(axes, (0.0, 1e-12, 1e-7, 1e-3, np.pi - 1e-7, np.pi)):
        out.append(Rotation.from_rotvec(axis * angle).as_matrix())
    out += [np.diag([1.0, -1.0, -1.0]), np.diag([-1.0, 1.0, -1.0]), np.diag([-1.0, -1.0, 1.0])]
    return out


def test_quaternions_match_scipy_up_to_sign():
    for R in _random_rotations(200):
        q = rot.quat_from_matrix(R)
        want = Rotation.from_matrix(R).as_quat()
        assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-15)
        assert min(np.abs(q - want).max(), np.abs(q + want).max()) < 1e-14
        np.testing.assert_allclose(rot.matrix_from_quat(q), R, rtol=0, atol=1e-14)
    for q in RNG.normal(size=(100, 4)):  # not of unit norm: scipy normalises too
        np.testing.assert_allclose(rot.matrix_from_quat(q), Rotation.from_quat(q).as_matrix(),
                                   rtol=0, atol=1e-14)


def test_rotation_vectors_match_scipy():
    for R in _random_rotations(200):
        got, want = rot.rotvec_from_matrix(R), Rotation.from_matrix(R).as_rotvec()
        angle = np.linalg.norm(want)
        if abs(angle - np.pi) < 1e-6:  # a half turn: +axis and -axis are the same rotation
            assert np.linalg.norm(got) == pytest.approx(angle, abs=1e-12)
            np.testing.assert_allclose(Rotation.from_rotvec(got).as_matrix(), R, atol=1e-12)
        else:
            np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-15)


def test_a_slightly_skewed_matrix_gives_the_nearest_rotation_like_scipy():
    """The IK feeds products of rotations, orthogonal only to rounding."""
    for R in _random_rotations(50):
        skewed = R + RNG.normal(scale=1e-10, size=(3, 3))
        np.testing.assert_allclose(rot.rotvec_from_matrix(skewed),
                                   Rotation.from_matrix(skewed).as_rotvec(), atol=1e-9)
