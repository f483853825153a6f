"""What the synthetic camera's sensor adds to every frame: Gaussian luminance noise.

Two ways to the same statistics. :func:`fresh_noise` draws every sample anew for every frame
(OpenCV's generator, seeded by the frame number); :class:`NoisePool` draws two frames' worth
of samples once and gives each frame a window of them at a seeded random offset, so a frame
costs two saturating adds instead of a million fresh Gaussian samples. Within a frame the
noise is i.i.d. Gaussian either way; pooled frames reuse samples at other pixels.
"""

from __future__ import annotations

import functools

import cv2
import numpy as np

POOL_FRAMES = 2


def frame_seed(seed: int, n: int) -> int:
    """A 31-bit seed for frame n of a camera seeded ``seed``: reproducible, well mixed."""
    return int(np.random.SeedSequence([seed, n]).generate_state(1)[0] & 0x7FFFFFFF)


def fresh_noise(image: np.ndarray, sigma: float, seed: int, n: int) -> np.ndarray:
    """``image`` plus new Gaussian noise of ``sigma`` grey levels (the same in B, G and R, so a
    grey image sees exactly sigma), seeded by (seed, frame number)."""
    if sigma <= 0:
        return image.copy()
    cv2.setRNGSeed(frame_seed(seed, n))
    noise = np.empty(image.shape[:2], np.int16)
    cv2.randn(noise, 0.0, float(sigma))  # type: ignore[call-overload]  # the stub wants Scalars
    return cv2.add(image, cv2.merge([noise, noise, noise]), dtype=cv2.CV_8U)


@functools.lru_cache(maxsize=2)
def noise_pool(height_px: int, width_px: int, sigma: float, seed: int) -> NoisePool:
    """A pool for frames of this size, shared by cameras of the same size, sigma and seed (it
    is only read)."""
    return NoisePool(height_px, width_px, sigma, seed)


class NoisePool:
    """Gaussian noise for BGR frames of one size, from samples drawn once (see the module)."""

    def __init__(self, height_px: int, width_px: int, sigma: float, seed: int) -> None:
        self.shape = (height_px, width_px)
        self.sigma = float(sigma)
        self.seed = seed
        n = height_px * width_px * POOL_FRAMES
        rng = np.random.default_rng([seed, 3])
        noise = np.rint(rng.standard_normal(n, dtype=np.float32) * self.sigma)
        noise = np.clip(noise, -255, 255).astype(np.int16)
        # (n, 3): the same sample in B, G and R; split by sign for two saturating uint8 adds
        self._up = np.repeat(np.clip(noise, 0, 255).astype(np.uint8)[:, None], 3, axis=1)
        self._down = np.repeat(np.clip(-noise, 0, 255).astype(np.uint8)[:, None], 3, axis=1)

    def add(self, image: np.ndarray, n: int) -> np.ndarray:
        """A new image: ``image`` (h, w, 3) uint8 with frame n's noise, saturated to 0..255."""
        h, w = self.shape
        if self.sigma <= 0:
            return image.copy()
        span = h * w
        start = _mix(self.seed, n) % (len(self._up) - span)
        up = self._up[start : start + span].reshape(h, w, 3)
        down = self._down[start : start + span].reshape(h, w, 3)
        out = cv2.add(image, up)
        cv2.subtract(out, down, dst=out)
        return out


def _mix(seed: int, n: int) -> int:
    """A well-mixed 64-bit number from (seed, frame number): splitmix64's finaliser, far cheaper
    per frame than a seeded generator."""
    x = (seed * 0x9E3779B97F4A7C15 + (n + 1) * 0xBF58476D1CE4E5B9) & 0xFFFFFFFFFFFFFFFF
    x = ((x ^ (x >> 30)) * 0xBF58476D1CE4E5B9) & 0xFFFFFFFFFFFFFFFF
    x = ((x ^ (x >> 27)) * 0x94D049BB133111EB) & 0xFFFFFFFFFFFFFFFF
    return x ^ (x >> 31)
