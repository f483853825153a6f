"""What the synthetic camera's sensor adds to every frame: Gaussian luminance noise.

Two ways to the same statistics. :func:`fresh_noise` draws every sample anew for every frame
(OpenCV's generator, seeded by the frame number); :class:`NoisePool` draws two frames' worth
of samples once and gives each frame a window of them at a seeded random offset, so a frame
costs one saturating add instead of a million fresh Gaussian samples. Within a frame the
noise is i.i.d. Gaussian either way; pooled frames reuse samples at other pixels.
"""

from __future__ import annotations

import functools

import cv2
import numpy as np

from sim.counter_rng import mix64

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
        # (n, 3) int8: the same sample in B, G and R (beyond 127 levels only at sigma > 25)
        self._noise = np.repeat(np.clip(noise, -127, 127).astype(np.int8)[:, None], 3, axis=1)

    def add(self, image: np.ndarray, n: int) -> np.ndarray:
        """A new image: ``image`` (h, w, 3) uint8 with frame n's noise, saturated to 0..255."""
        if self.sigma <= 0:
            return image.copy()
        return self.add_offset(offset(image), n)

    def add_offset(self, shifted: np.ndarray, n: int) -> np.ndarray:
        """The same from the image as :func:`offset` gives it (kept so by the caller, as the
        camera's frame cache does): one saturating signed add and a flip of the top bit,
        instead of two passes with the noise split by sign."""
        h, w = self.shape
        if self.sigma <= 0:
            return offset(shifted).view(np.uint8)
        span = h * w
        start = _mix(self.seed, n) % (len(self._noise) - span)
        out = cv2.add(shifted, self._noise[start : start + span].reshape(h, w, 3))
        return offset(out, out=out).view(np.uint8)


def offset(image: np.ndarray, *, out: np.ndarray | None = None) -> np.ndarray:
    """uint8 levels as int8 ones 128 lower (and back, as uint8): the top bit flipped, so that
    int8 saturation is uint8 saturation. Into ``out`` when given (it may be ``image``)."""
    flipped = np.bitwise_xor(
        image.view(np.uint8), np.uint8(0x80), out=out.view(np.uint8) if out is not None else None
    )
    return flipped.view(np.int8)


def _mix(seed: int, n: int) -> int:
    """A well-mixed 64-bit number from (seed, frame number): splitmix64's finaliser, far cheaper
    per frame than a seeded generator."""
    return mix64((seed * 0x9E3779B97F4A7C15 + (n + 1) * 0xBF58476D1CE4E5B9) & 0xFFFFFFFFFFFFFFFF)
