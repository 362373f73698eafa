"""Seeded image noise: reproducible, clipped, of the requested spread."""

from __future__ import annotations

import numpy as np

from handeye_core.noise import BLOCK, NoiseSource, noise_array


def _draw(src: NoiseSource, n: int) -> np.ndarray:
    return np.array([src.next() for _ in range(n)])


def test_same_seed_same_sequence_and_matches_noise_array():
    a = _draw(NoiseSource(7, 1.0, 0.0), BLOCK + 100)
    b = _draw(NoiseSource(7, 1.0, 0.0), BLOCK + 100)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(a, noise_array(7, BLOCK + 100))
    assert not np.array_equal(a, _draw(NoiseSource(8, 1.0, 0.0), BLOCK + 100))


def test_clip_and_sigma():
    sigma, clip = 5.0 / 3.0, 5.0
    n = _draw(NoiseSource(0, sigma, clip), 50000)
    assert np.abs(n).max() <= clip
    assert np.mean(np.abs(n) == clip) < 0.01  # 3-sigma clip touches ~0.27 %
    assert abs(n.mean()) < 0.03
    # std of a normal clipped at 3 sigma is 0.9866 sigma (truncated-moment formula with the
    # clipped mass at the bounds), about 1.64 px here.
    assert 0.97 * sigma <= np.std(n) <= 1.0 * sigma


def test_zero_sigma_is_silent():
    assert np.all(_draw(NoiseSource(3, 0.0, 5.0), 100) == 0.0)
