"""Seeded, clipped Gaussian image noise.

Standard normals are drawn from ``numpy.random.default_rng(seed)`` in fixed blocks of
``BLOCK`` frames x 2 axes, so the k-th frame's noise depends only on the seed and k: the same
preset and seed give the same trace bit for bit, and a batch run can draw the same sequence.
sigma and the clip are applied on use, so they can change during a run.
"""

from __future__ import annotations

import numpy as np

BLOCK = 4096


def normal_block(rng: np.random.Generator) -> np.ndarray:
    """The next block of standard normals (BLOCK, 2) of a generator (what the kernel is fed)."""
    return rng.standard_normal((BLOCK, 2))


def clip_noise(sigma: float, clip: float, zx: float, zy: float) -> tuple[float, float]:
    """The noise (px) of standard normals (zx, zy): clip(sigma z, -clip, clip) (clip inf: none)."""
    from .kernel import frame_noise

    return frame_noise(sigma, clip, zx, zy)


class NoiseSource:
    """Per-frame image noise (nx, ny) px: clip(sigma * N(0, 1), -clip, clip), frame by frame
    (the kernel draws the same blocks and applies the same compiled rule, kernel.frame_noise)."""

    def __init__(self, seed: int, sigma: float, clip: float):
        self._rng = np.random.default_rng(seed)
        self._block = np.zeros((0, 2))
        self._i = BLOCK
        self.set_level(sigma, clip)

    def set_level(self, sigma: float, clip: float) -> None:
        """Change sigma (px) and clip (px; 0 = none) from the next frame on."""
        self.sigma = sigma
        self.clip = clip if clip > 0.0 else float("inf")

    def next(self) -> tuple[float, float]:
        """Noise of the next frame, px."""
        if self._i >= BLOCK:
            self._block = normal_block(self._rng)
            self._i = 0
        zx, zy = self._block[self._i]
        self._i += 1
        return clip_noise(self.sigma, self.clip, float(zx), float(zy))


def noise_array(seed: int, frames: int) -> np.ndarray:
    """Standard normals (frames, 2) of the same sequence NoiseSource(seed) draws."""
    rng = np.random.default_rng(seed)
    blocks = -(-frames // BLOCK)
    return np.concatenate([normal_block(rng) for _ in range(max(blocks, 1))])[:frames]
